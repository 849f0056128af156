"""Metric presets: what each reproduces, as Python constants. Weights live here and nowhere else."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from simbench.metrics import METRICS, PAIRWISE_METRICS


@dataclass(frozen=True, slots=True)
class Preset:
    """How sub-metrics combine into one score: prod(multipliers) * sum(w * m) / sum(w).

    ``ep_masked``: v1.1 multiplies raw progress by NC*DAC before normalising (so EP = 0 when either
    is 0); v2.2 normalises unmasked progress by the masked maximum. ``ttc_truncate``: final states TTC
    skips (v2.2: 9, its observation ends at 4 s). ``human_filter``: sub-scores in ``filterable``
    become 1 where the human's own is exactly 0 (NAVSIM since 2025-09-29).
    """

    name: str
    multipliers: tuple[str, ...]
    weights: tuple[tuple[str, float], ...]
    ep_masked: bool
    ttc_truncate: int
    ddc_skip_intersections: bool
    drop_initial_overlaps: bool
    human_filter: bool
    filterable: tuple[str, ...] = ()
    progress_threshold: float = 5.0  # [m] below it every proposal gets EP = 1 (v1.1: unless a multiplier is 0)
    score_name: str = "score"  # what the combined score is called: "pdms" (v1.1), "epdms" (v2.2)
    #: derived once (a scorer reads them, and hashes the preset, for every scene it scores)
    _metric_names: tuple[str, ...] = field(init=False, repr=False, compare=False)
    _hash: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        known = set(METRICS) | set(PAIRWISE_METRICS)
        for field_name, names in (
            ("multipliers", self.multipliers),
            ("weights", [n for n, _ in self.weights]),
            ("filterable", self.filterable),
        ):
            unknown = [n for n in names if n not in known]
            if unknown:
                raise ValueError(f"Preset {self.name!r}.{field_name}: unknown metrics {unknown}; known: {sorted(known)}")
        if any(w < 0 for _, w in self.weights):
            raise ValueError(f"Preset {self.name!r}.weights: expected non-negative weights, got {self.weights}")
        object.__setattr__(self, "_metric_names", self.multipliers + tuple(n for n, _ in self.weights))
        object.__setattr__(self, "_hash", hash(tuple(getattr(self, f.name) for f in fields(self) if f.compare)))

    def __hash__(self) -> int:  # the generated one hashes every field on every call
        return self._hash

    def __reduce__(self):  # rebuilt through __init__: a string's hash differs from one process to the next
        return type(self), tuple(getattr(self, f.name) for f in fields(self) if f.init)

    @property
    def metric_names(self) -> tuple[str, ...]:
        """Multipliers then weighted metrics, in the preset's order."""
        return self._metric_names


NAVSIM_V1_1 = Preset(
    name="navsim-v1.1",
    score_name="pdms",
    multipliers=("nc", "dac"),
    weights=(("ep", 5.0), ("ttc", 5.0), ("c", 2.0), ("ddc", 0.0)),
    ep_masked=True,
    ttc_truncate=0,
    ddc_skip_intersections=False,
    drop_initial_overlaps=False,
    human_filter=False,
)

NAVSIM_V2_2 = Preset(
    name="navsim-v2.2",
    score_name="epdms",
    multipliers=("nc", "dac", "ddc", "tlc"),
    weights=(("ep", 5.0), ("ttc", 5.0), ("lk", 2.0), ("hc", 2.0), ("ec", 2.0)),
    ep_masked=False,
    ttc_truncate=9,
    ddc_skip_intersections=True,
    drop_initial_overlaps=True,
    human_filter=True,
    filterable=("nc", "dac", "ddc", "tlc", "ttc", "lk"),
)

PRESETS: dict[str, Preset] = {p.name: p for p in (NAVSIM_V1_1, NAVSIM_V2_2)}


def preset(name: str | Preset) -> Preset:
    """The preset called ``name``; unknown names list the known ones."""
    if isinstance(name, Preset):
        return name
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
