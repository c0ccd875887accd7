"""What an episode is, what it gives, and how one runs: plan, tasks, runner, journal, progress, house sets."""
