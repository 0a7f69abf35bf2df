"""Muscles (MODEL_SPEC §3): musculoskeletal geometry and Hill-type MTU dynamics."""
