"""`results.json` and `summary.md` (DESIGN §7): per-episode records, per house and policy SPL and
success rate, with 95% bootstrap confidence intervals, in the paper's Table A shape (one row per
policy, one column per house, plus all houses together), and each policy's paired SPL difference
against the baseline `random` over the episodes both ran, with a 95% paired bootstrap interval
(episodes resampled with replacement, the same resample for both policies); with `--compare A:B`,
the same paired difference between two named policies (results.json "compared")."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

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


def sort_records(records: list[EpisodeRecord], policies: list[str]) -> list[EpisodeRecord]:
    order = {p: i for i, p in enumerate(policies)}
    return sorted(records, key=lambda r: (r.house, r.episode, order.get(r.policy, len(order)), r.policy))


def write_results(out: Path, records: list[EpisodeRecord], meta: dict,
                  compare: Sequence[tuple[str, str]] = ()) -> dict:
    summary = summarise(records)
    versus = paired(records)
    near = summarise_near(records)
    results = {"episodes": [r.to_json() for r in records], "summary": summary, "paired_vs_random": versus,
               "near_target": near, "meta": meta}
    if compare:
        results["compared"] = compared(records, compare)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary, meta, versus, near, results.get("compared")))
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
                     compare: dict[str, dict[str, dict]] | None = None) -> str:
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
    lines += near_markdown(near or {})
    return "\n".join(lines)
