"""Where episodes run (executors/base.py: the protocol)."""
