"""Sensors (MODEL_SPEC §2.7, §2.10): vestibular and contact sensing, their filters, named sensor vectors."""
