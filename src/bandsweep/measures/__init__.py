"""Measures of a run: band fits, time-block errors, run metrics and their declarations,
agglomeration, row coherence, the split-bottom cell's zones."""
