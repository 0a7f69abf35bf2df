"""Supraspinal layer (MODEL_SPEC §6): state machine, balance, planner, internal model, schedules."""
