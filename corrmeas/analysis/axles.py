"""Which axles saw a finding: the cross-check between the channels of one rail.

Every axle of a rail runs over the same rail, its geometry placed at the rail's own
chainage (the pipeline subtracts each axle's offset). A rail defect is therefore seen
by every axle of its rail that has data there; a finding on one axle only is at best
unconfirmed — estimator noise near a threshold, or something of that wheel. The
findings stay per channel (each axle is measured and reported); this module adds, per
finding, the channels of its rail that found the same thing:

* corrugation: a corrugation finding whose dominant wavelength is within
  ``corrugation.wavelength_tolerance_rel`` (5 %, the tolerance that joins sections into a patch) and
  whose extent overlaps;
* weld, joint, squat: a dip finding of any of these kinds (the kind of a borderline dip
  may differ between axles) within ``dip_match_m`` (0.5 m) in chainage;
* wheel: a state of that wheel, not of the rail — only its own channel.

Examples
--------
>>> from corrmeas.analysis.model import Finding
>>> def corr(a, b, lam):
...     return Finding("left", "corrugation", a, b, (a + b) / 2, lam, "30-100mm", 40.0,
...                    14.0, None, b - a, "high", a, b)
>>> found = [(0, corr(2000.1, 2399.9, 0.0600)), (2, corr(2000.2, 2399.8, 0.0601)),
...          (0, corr(6178.5, 6187.0, 0.4464))]
>>> seen_by(found, {"left": (0, 2)})
[(0, 2), (0, 2), (0,)]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from corrmeas.analysis.model import Finding

#: Kinds of isolated dips, matched with one another.
DIP_KINDS = frozenset({"weld", "joint", "squat"})


def _same(a: Finding, b: Finding, wavelength_tol_rel: float, dip_match_m: float) -> bool:
    if a.kind == "corrugation" and b.kind == "corrugation":
        la, lb = a.dominant_wavelength_m, b.dominant_wavelength_m
        if la is None or lb is None or lb <= 0:
            return False
        lo_a, hi_a = sorted((a.start_m, a.end_m))
        lo_b, hi_b = sorted((b.start_m, b.end_m))
        return abs(la / lb - 1.0) <= wavelength_tol_rel and lo_a <= hi_b and lo_b <= hi_a
    if a.kind in DIP_KINDS and b.kind in DIP_KINDS:
        return abs(a.chainage_m - b.chainage_m) <= dip_match_m
    return False


def seen_by(
    findings: Sequence[tuple[int, Finding]],
    rail_channels: Mapping[str, Sequence[int]],
    *,
    wavelength_tol_rel: float = 0.05,
    dip_match_m: float = 0.5,
) -> list[tuple[int, ...]]:
    """Per finding ``(channel, finding)``, the sorted channels of its rail that found it
    (its own channel always among them)."""
    by_channel: dict[int, list[Finding]] = {}
    for ch, f in findings:
        by_channel.setdefault(ch, []).append(f)
    out: list[tuple[int, ...]] = []
    for ch, f in findings:
        seen = {ch}
        if f.kind != "wheel":
            for other in rail_channels.get(f.rail, ()):
                if other != ch and any(_same(f, g, wavelength_tol_rel, dip_match_m)
                                       for g in by_channel.get(other, ())):
                    seen.add(other)
        out.append(tuple(sorted(seen)))
    return out
