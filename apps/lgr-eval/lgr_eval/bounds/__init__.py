"""Evaluation-only rankers (ground truth, chance) and the variants that name them."""
