"""The body (MODEL_SPEC §2): the multibody plant, its SDF, compiled kinematics."""
