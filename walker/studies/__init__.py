"""Studies: the experiments of the paper (reaching, walking), their analysis and outputs."""
