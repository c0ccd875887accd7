"""`results.json` and `summary.md` (DESIGN §7): per-episode records, per house and policy SPL and
success rate, with 95% bootstrap confidence intervals, in the paper's Table A shape (one row per
policy, one column per house, plus all houses together), and each policy's paired SPL difference
against the baseline `random` over the episodes both ran, with a 95% paired bootstrap interval
(episodes resampled with replacement, the same resample for both policies); with `--compare A:B`,
the same paired difference between two named policies (results.json "compared"); and, over all
houses, each policy's SPL per episode stratum and per target group (issue 32, results.json
"strata"), with those paired differences per cell."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lgr_common.messages.commands import STRATA
from lgr_common.vocabulary import TARGET_GROUPS, target_group

from lgr_eval.measures.near_target import near_markdown, summarise_near
from lgr_eval.episodes.runner import EpisodeRecord

ALL = "all"
BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = 0
"""Fixed: the intervals of a results file never change between two reports of it."""


def bootstrap_ci(values: Sequence[float], level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (episodes resampled with replacement)."""
    data = np.asarray(values, dtype=np.float64)
    if data.size == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, data.size, size=(samples, data.size))].mean(axis=1)
    tail = (1.0 - level) / 2 * 100
    low, high = np.percentile(means, [tail, 100 - tail])
    return float(low), float(high)


BASELINE = "random"


def paired_difference(pairs: Sequence[tuple[float, float]], level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES,
                      seed: int = BOOTSTRAP_SEED) -> dict:
    """Mean of a - b over paired episodes, its 95 % paired bootstrap interval, and the relative
    gain mean(a) / mean(b) - 1 (None when mean(b) is 0)."""
    if not pairs:
        return {"diff": float("nan"), "ci95": [float("nan"), float("nan")], "n": 0, "relative": None}
    a = np.array([p[0] for p in pairs], dtype=np.float64)
    b = np.array([p[1] for p in pairs], dtype=np.float64)
    low, high = bootstrap_ci(a - b, level, samples, seed)
    base = float(b.mean())
    return {"diff": float((a - b).mean()), "ci95": [low, high], "n": len(pairs),
            "relative": float(a.mean() / base - 1.0) if base > 0 else None}


def _differences(records: list[EpisodeRecord], rows: list[tuple[str, str, str]],
                 key: str = "spl") -> dict[str, dict[str, dict]]:
    """{house: {name: paired difference of policy a against policy b}} for each row (name, a, b),
    over the episodes both ran, plus "all"."""
    by = {(r.house, r.episode, r.policy): float(getattr(r, key)) for r in records}
    houses = sorted({r.house for r in records})
    out: dict[str, dict[str, dict]] = {}
    for house in [*houses, ALL] if len(houses) > 1 else houses:
        out[house] = {}
        for name, a, b in rows:
            pairs = [(v, by[(h, e, b)]) for (h, e, p), v in by.items()
                     if p == a and (house == ALL or h == house) and (h, e, b) in by]
            if pairs:
                out[house][name] = paired_difference(pairs)
    return out


def paired(records: list[EpisodeRecord], baseline: str = BASELINE, key: str = "spl") -> dict[str, dict[str, dict]]:
    """{house: {policy: paired difference against the baseline}} plus "all" (no baseline: {})."""
    if not any(r.policy == baseline for r in records):
        return {}
    policies = [p for p in dict.fromkeys(r.policy for r in records) if p != baseline]
    return _differences(records, [(p, p, baseline) for p in policies], key)


def compared(records: list[EpisodeRecord], pairs: Sequence[tuple[str, str]]) -> dict[str, dict[str, dict]]:
    """`lgr eval --compare A:B`: {house: {"A − B": paired SPL difference}} plus "all" — e.g. a
    policy against its knowledge-free bound (`lgr-fused` − `lgr-fused@frontier`)."""
    return _differences(records, [(f"{a} − {b}", a, b) for a, b in pairs])


def _cell(records: list[EpisodeRecord]) -> dict:
    spl = [r.spl for r in records]
    success = [1.0 if r.success else 0.0 for r in records]
    return {
        "spl": float(np.mean(spl)), "success_rate": float(np.mean(success)), "n": len(records),
        "spl_ci95": list(bootstrap_ci(spl)), "success_rate_ci95": list(bootstrap_ci(success)),
        "soft_spl": float(np.mean([r.soft_spl for r in records])),
        "path_length_m": float(np.mean([r.path_length_m for r in records])),
        "viewpoints": float(np.mean([r.viewpoints for r in records])),
        "ranker_calls": float(np.mean([r.ranker_calls for r in records])),
        "errors": sum(1 for r in records if r.error),
    }


def summarise(records: list[EpisodeRecord]) -> dict[str, dict[str, dict]]:
    """{house: {policy: {"spl", "success_rate", "n", …}}}, plus the house "all"."""
    houses = sorted({r.house for r in records})
    policies = list(dict.fromkeys(r.policy for r in records))
    summary: dict[str, dict[str, dict]] = {}
    for house in [*houses, ALL] if len(houses) > 1 else houses:
        summary[house] = {}
        for policy in policies:
            chosen = [r for r in records if r.policy == policy and (house == ALL or r.house == house)]
            if chosen:
                summary[house][policy] = _cell(chosen)
    return summary


# -- strata and target groups (issue 32) ---------------------------------------------------------
DECISION_ROOM_SPECIFIC = "decision+room_specific"
"""The cell where room knowledge should show most: a wrong branch on the way to a bed, toilet or sofa."""
CELL_TITLES = {"start_room": "start room", "no_decision": "no decision", "decision": "decision",
               "room_specific": "bed, toilet, sofa", "exploration": "TV, chair, plant", "other": "other targets",
               DECISION_ROOM_SPECIFIC: "decision × bed, toilet, sofa"}


def strata_cells_of(record: EpisodeRecord) -> list[str]:
    """The cells an episode counts in: its stratum (if recorded), its target group, and the
    decision × room-specific cell."""
    group = target_group(record.target)
    cells = [group]
    if record.stratum is not None:
        cells.insert(0, record.stratum)
        if record.stratum == "decision" and group == "room_specific":
            cells.append(DECISION_ROOM_SPECIFIC)
    return cells


def _strata_order(records: list[EpisodeRecord]) -> list[str]:
    """Every stratum and group, so every summary has the same columns ("other" only when a
    `--targets` run drew a target outside the two groups)."""
    other = ["other"] if any(target_group(r.target) == "other" for r in records) else []
    return [*STRATA, *TARGET_GROUPS, *other, DECISION_ROOM_SPECIFIC]


def strata(records: list[EpisodeRecord], rows: Sequence[tuple[str, str, str]] = ()) -> dict:
    """Over all houses: {"cells": [cell names], "spl": {policy: {cell: {"spl", "spl_ci95",
    "success_rate", "n"}}}, "paired": {row name: {cell: paired SPL difference}}} for each row
    (name, a, b) of policies; {} when no record has a stratum (records from before issue 32)."""
    if not any(r.stratum is not None for r in records):
        return {}
    cells = _strata_order(records)
    by_cell: dict[str, list[EpisodeRecord]] = {c: [] for c in cells}
    for r in records:
        for c in strata_cells_of(r):
            by_cell[c].append(r)
    policies = list(dict.fromkeys(r.policy for r in records))
    spl: dict[str, dict[str, dict]] = {}
    for policy in policies:
        spl[policy] = {}
        for c in cells:
            chosen = [r.spl for r in by_cell[c] if r.policy == policy]
            success = [1.0 if r.success else 0.0 for r in by_cell[c] if r.policy == policy]
            if chosen:
                spl[policy][c] = {"spl": float(np.mean(chosen)), "spl_ci95": list(bootstrap_ci(chosen)),
                                  "success_rate": float(np.mean(success)), "n": len(chosen)}
    paired_cells: dict[str, dict[str, dict]] = {}
    for name, a, b in rows:
        paired_cells[name] = {}
        for c in cells:
            by = {(r.house, r.episode, r.policy): r.spl for r in by_cell[c]}
            pairs = [(v, by[(h, e, b)]) for (h, e, p), v in by.items() if p == a and (h, e, b) in by]
            if pairs:
                paired_cells[name][c] = paired_difference(pairs)
    return {"cells": cells, "spl": spl, "paired": paired_cells}


def strata_rows(records: list[EpisodeRecord], compare: Sequence[tuple[str, str]] = ()) -> list[tuple[str, str, str]]:
    """The paired rows of the strata section: each policy against `random` (when it ran), then
    the `--compare` pairs."""
    policies = list(dict.fromkeys(r.policy for r in records))
    rows = [(f"{p} − {BASELINE}", p, BASELINE) for p in policies if p != BASELINE and BASELINE in policies]
    return rows + [(f"{a} − {b}", a, b) for a, b in compare]


def strata_markdown(table: dict) -> list[str]:
    """The summary.md section of `strata` (empty for {})."""
    if not table:
        return []
    cells = table["cells"]
    head = "| {} | " + " | ".join(CELL_TITLES.get(c, c) for c in cells) + " |"
    rule = "|---|" + "---|" * len(cells)
    lines = ["## SPL by episode stratum and target group (all houses)", "",
             "Strata (`lgr_simulator.strata`): *start room*, the target stands in the start room; *no decision*, "
             "no room on the shortest way opens onto a room off it; *decision*, at least one does (a wrong "
             "branch). Target groups: room-specific (bed, toilet, sofa) and exploration (TV, chair, plant). "
             "Cells: mean SPL [95% bootstrap CI] (n episodes).", "", head.format("policy"), rule]
    for policy, row in table["spl"].items():
        lines.append(f"| {policy} | " + " | ".join(_fmt_n(row.get(c)) for c in cells) + " |")
    lines.append("")
    if table["paired"]:
        lines += ["Paired SPL differences per cell, over the episodes both ran [95% paired bootstrap CI] (n).", "",
                  head.format("A − B"), rule]
        for name, row in table["paired"].items():
            lines.append(f"| {name} | " + " | ".join(_fmt_diff_n(row.get(c)) for c in cells) + " |")
        lines.append("")
    return lines


def _fmt_n(cell: dict | None) -> str:
    if cell is None:
        return "–"
    low, high = cell["spl_ci95"]
    return f"{cell['spl']:.3f} [{low:.2f}, {high:.2f}] ({cell['n']})"


def _fmt_diff_n(cell: dict | None) -> str:
    if cell is None:
        return "–"
    low, high = cell["ci95"]
    return f"{cell['diff']:+.3f} [{low:+.3f}, {high:+.3f}] ({cell['n']})"


def sort_records(records: list[EpisodeRecord], policies: list[str]) -> list[EpisodeRecord]:
    order = {p: i for i, p in enumerate(policies)}
    return sorted(records, key=lambda r: (r.house, r.episode, order.get(r.policy, len(order)), r.policy))


def write_results(out: Path, records: list[EpisodeRecord], meta: dict,
                  compare: Sequence[tuple[str, str]] = ()) -> dict:
    summary = summarise(records)
    versus = paired(records)
    near = summarise_near(records)
    by_stratum = strata(records, strata_rows(records, compare))
    results = {"episodes": [r.to_json() for r in records], "summary": summary, "paired_vs_random": versus,
               "near_target": near, "meta": meta}
    if compare:
        results["compared"] = compared(records, compare)
    if by_stratum:
        results["strata"] = by_stratum
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary, meta, versus, near, results.get("compared"),
                                                     by_stratum))
    return results


def _fmt(cell: dict | None, key: str) -> str:
    if cell is None:
        return "–"
    low, high = cell[f"{key}_ci95"]
    return f"{cell[key]:.3f} [{low:.2f}, {high:.2f}]"


def _fmt_diff(cell: dict | None) -> str:
    if cell is None:
        return "–"
    low, high = cell["ci95"]
    relative = f" ({cell['relative']:+.0%})" if cell.get("relative") is not None else ""
    return f"{cell['diff']:+.3f} [{low:+.3f}, {high:+.3f}]{relative}"


def _difference_table(title: str, intro: str, head: str, names: list[str], cells: dict[str, dict[str, dict]],
                      houses: list[str]) -> list[str]:
    """A markdown table of paired differences: one row per name, one column per house."""
    lines = [f"## {title}", "", intro, "", f"| {head} | " + " | ".join(houses) + " |", "|---|" + "---|" * len(houses)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(_fmt_diff(cells.get(h, {}).get(name)) for h in houses) + " |")
    return lines + [""]


def summary_markdown(summary: dict[str, dict[str, dict]], meta: dict,
                     versus: dict[str, dict[str, dict]] | None = None, near: dict[str, dict] | None = None,
                     compare: dict[str, dict[str, dict]] | None = None, by_stratum: dict | None = None) -> str:
    houses = list(summary)
    policies = list(dict.fromkeys(p for cells in summary.values() for p in cells))
    lines = [f"# ObjectNav results: {meta.get('command', '')}".rstrip(), ""]
    counts = ", ".join(f"{h}: {max((c['n'] for c in summary[h].values()), default=0)}" for h in houses)
    lines += [f"Episodes per policy — {counts}. Seed {meta.get('seed')}, mode {meta.get('mode')}. "
              "Cells: mean [95% bootstrap CI].", ""]
    for key, title in (("spl", "SPL"), ("success_rate", "Success rate")):
        lines += [f"## {title}", "", "| policy | " + " | ".join(houses) + " |",
                  "|---|" + "---|" * len(houses)]
        for policy in policies:
            lines.append(f"| {policy} | " + " | ".join(_fmt(summary[h].get(policy), key) for h in houses) + " |")
        lines.append("")
    if versus:
        lines += _difference_table(
            f"SPL − {BASELINE}, paired",
            "Mean difference over the episodes both ran [95% paired bootstrap CI] (relative SPL gain).",
            "policy", [p for p in policies if p != BASELINE], versus, houses)
    if compare:
        lines += _difference_table(
            "SPL, paired comparisons (`--compare`)",
            "Mean difference A − B over the episodes both ran [95% paired bootstrap CI] (relative).",
            "A − B", list(dict.fromkeys(n for cells in compare.values() for n in cells)), compare, houses)
    lines += strata_markdown(by_stratum or {})
    lines += near_markdown(near or {})
    return "\n".join(lines)
