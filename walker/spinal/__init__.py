"""Spinal layer (MODEL_SPEC §5): stretch reflexes, stance reflexes, leg selection."""
