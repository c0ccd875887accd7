"""The LGR evaluation: the top floor of the house, the only package that imports the services.

Its commands (`lgr eval`, `lgr eval-ranker`, `lgr perception eval|dataset`) are registered under
the `lgr.commands` entry points, as every service's are. Each folder is one kind of thing, and
every import points down the list:

    commands/    argument parsing only: checks the arguments, builds a typed plan, picks an executor
    studies/     studies beyond single episodes: ranking quality, MRID sequences, perception
    executors/   where episodes run: this loop (inline), worker processes (pool), Ray (ray_cluster);
                 one protocol (executors/base.py): sample(plan), run(plan, tasks, progress)
    backends/    what runs one robot's episode: the running services (services), the services
                 in this process (inprocess), and a recording around either (recording)
    results/     results.json and summary.md (report), the map pictures (pictures: a hook the
                 runner is handed, never imported by it)
    episodes/    the plan, the task and record types, the runner, the resume journal, progress,
                 the protocol's house sets and house checks
    bounds/      evaluation-only rankers (oracle, shuffled, room knowledge) and the variants
                 `POLICY[@RANKER][+NOISE]` that name them
    measures/    the habitat-shaped measures only the evaluation can take (near_target)

`--mode services` imports no service package but the navigator's (policy names, measures): the
evaluator image installs lgr-common, lgr-cli, lgr-navigator and this package only.
"""
