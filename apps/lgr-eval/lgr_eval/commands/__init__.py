"""`lgr` commands of the evaluation: argument parsing only."""
