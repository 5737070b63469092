"""Identification from data and scoring: Markov parameters, identify, scores, report and figures."""
