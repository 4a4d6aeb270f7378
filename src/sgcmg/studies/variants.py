"""The configurations compared in the seed study: each a label, a preset and a transform.

The seed's own cases are ``harmonic`` and ``direct``; resonance-suppression
strategies add ``harmonic+notch`` and ``harmonic+<strategy>`` here, and the
study runs every variant in both scenarios.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..params import Params, preset

__all__ = ["Variant", "paper_variants"]


@dataclass(frozen=True)
class Variant:
    """One configuration of the study."""

    label: str
    preset: str
    transform: Callable[[Params], Params]
    description: str

    def params(self, base: Params | None = None) -> Params:
        """The parameter set of this variant (from its preset unless ``base`` is given)."""
        return self.transform(base if base is not None else preset(self.preset))


def _same(p: Params) -> Params:
    return p


def paper_variants() -> list[Variant]:
    """Every configuration of the study, the seed's two first."""
    return [
        Variant("harmonic", "seed-harmonic", _same, "motor → harmonic drive (N = 120) → gimbal, the seed's geared servo"),
        Variant("direct", "seed-direct", _same, "frameless torque motor on the gimbal axis, the seed's case without gear"),
    ]
