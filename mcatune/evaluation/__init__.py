"""Evaluation of one parameter set: the washout and platform FMUs run over a trace, the
objective indicators, the workspace rule, false cues, the envelope certificate, fault
isolation and the hand-scaled baseline."""
