"""Model layer 0: names, numbers and types of the model (MODEL_SPEC §4, the data files), scenarios."""
