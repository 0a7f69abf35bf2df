"""walker: a Drake-based neuromuscular model of human walking (Ramadan et al., Sci. Rep. 2022)."""

__version__ = "0.1.0"
