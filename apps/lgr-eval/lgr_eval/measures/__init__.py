"""Measures only the evaluation can take (it knows the ground truth)."""
