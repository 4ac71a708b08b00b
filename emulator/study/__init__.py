"""Studies over the truth and the fix: the paper's k sweep, its plots, truth plots."""
