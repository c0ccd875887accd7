"""results.json, summary.md and the map pictures."""
