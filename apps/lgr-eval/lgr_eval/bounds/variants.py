"""What one evaluated "policy" of `lgr eval` is: a navigator policy, the ranker behind it and the
perception noise, written `POLICY[@RANKER][+NOISE]`:

    lgr-fused                  the navigator's lgr-fused on the real ranker, the configured noise
    lgr-fused@oracle           ... on the ground-truth ranking (lgr_eval.bounds.rankers)
    lgr-fused@room-ceiling     ... on the room-knowledge ceiling (lgr_eval.bounds.room_ceiling)
    lgr@shuffled+perfect       lgr on a random ranking, with perfect perception
    random+perfect             Random Frontier with perfect perception

Every variant of a run drives the same episodes, so each is compared with `random` pairwise.
Rankers other than `service` and noise presets are in-process only (they read ground truth or
build a second detector in the evaluating process).

A *profile* is a named set of core settings applied to the whole run (`--profile`): `default`
(the shipped settings), `paper` (the paper's choices where they differ from ours) or
`knowledge` (issue 32's knowledge path); see `PROFILES`.
"""

from __future__ import annotations

from dataclasses import dataclass

from lgr_eval.bounds.rankers import RANKER_ALIASES, RANKERS, ranker_name


def noises() -> tuple[str, ...]:
    """The perception noise presets a variant may name: those of `lgr_perception.config` (one
    place). None where perception is not installed: the evaluator image runs `--mode services`,
    which names no preset (a preset builds a detector in the evaluating process)."""
    try:
        from lgr_perception.config import NOISE_PRESETS
    except ImportError:
        return ()
    return tuple(NOISE_PRESETS)


@dataclass(frozen=True)
class Variant:
    policy: str
    ranker: str = "service"
    noise: str | None = None
    """A perception noise preset; None: whatever LGR_PERCEPTION_NOISE says."""

    @property
    def name(self) -> str:
        out = self.policy
        if self.ranker != "service":
            out += f"@{self.ranker}"
        if self.noise is not None:
            out += f"+{self.noise}"
        return out

    @property
    def in_process_only(self) -> bool:
        return self.ranker != "service" or self.noise is not None


def parse_variant(spec: str, known_policies: set[str] | None = None) -> Variant:
    """`POLICY[@RANKER][+NOISE]`; raises ValueError naming what is wrong."""
    text = spec.strip()
    head, plus, noise = text.partition("+")
    policy, at, ranker = head.partition("@")
    if not policy or (at and not ranker) or (plus and not noise):
        raise ValueError(f"bad policy {spec!r}: write POLICY[@RANKER][+NOISE]")
    if known_policies is not None and policy not in known_policies:
        raise ValueError(f"unknown policy {policy!r} in {spec!r}; choose from {sorted(known_policies)}")
    if at and ranker not in RANKERS and ranker not in RANKER_ALIASES:
        raise ValueError(f"unknown ranker {ranker!r} in {spec!r}; choose from {list(RANKERS)}")
    ranker = ranker_name(ranker)
    if plus and noise not in (known := noises()):
        if not known:
            raise ValueError(f"{spec!r}: a perception noise preset runs in process, with lgr-perception, "
                             "which is not installed here")
        raise ValueError(f"unknown perception noise {noise!r} in {spec!r}; choose from {list(known)}")
    return Variant(policy, ranker or "service", noise or None)


PROFILES: dict[str, dict[str, dict[str, object]]] = {
    "default": {},
    "paper": {
        # The paper adds the reciprocal-rank vectors of every observation (its RRF section).
        # ... and ranks the whole frontier list in one query when it is short.
        "mapper": {"score_fusion": "sum", "rrf_k": 0.0, "list_query_max_frontiers": 5},
        # It drives to the chosen frontier, then looks again; no hysteresis, no lookouts; its
        # score vector is S_i = w_i / r_i (no floor), w decreasing in the distance (the paper
        # leaves the form open: we take 1 / (1 + d / 6 m)).
        "navigator": {"max_segment_m": None, "hysteresis": 0.0, "lookout_spacing_m": None,
                      "fused_score_floor": 0.0, "fused_weight": "inverse"},
    },
    # Issue 32's knowledge path: the ranker's P(target | view) fused as it is (not its rank), and
    # exploration as the navigator's own term, U = w(d) · (floor + 0.5 · e + 2 · P). Chosen on
    # tuning-branching; not the default (it did not raise lgr-fused there: navigator README).
    "knowledge": {
        "mapper": {"score_source": "knowledge"},
        "navigator": {"fused_explore_weight": 0.5, "fused_knowledge_weight": 2.0},
    },
}
"""Overrides of `MapperConfig` / `NavigatorConfig` fields, by core. The paper's third difference
(an empty view is classified `wall` and ranked last) lives inside the ranker's backend and is not
switched here (see the navigator README)."""

PROFILE_ENV = "LGR_EVAL_PROFILE"
"""How the profile reaches `--jobs` worker processes (spawned: they inherit the environment)."""
