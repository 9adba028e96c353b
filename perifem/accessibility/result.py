"""The result type shared by every accessibility method (exact, baseline, FFT)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

JSON_KEYS = ("accessibility", "inaccessibility", "angular_coverage", "grain_area", "hull_area",
             "rotations", "arc_segments", "method", "inaccessibility_bracket", "seconds")
"""Keys of :meth:`AccessibilityResult.to_json` (plus ``voxel_size`` when set, for 3D)."""


@dataclass
class AccessibilityResult:
    """Accessibility metrics of one grain.

    Attributes
    ----------
    accessibility : float
        A = |Acc ∩ H| / |H| (dimensionless).
    inaccessibility : float
        I = |H ∖ (D ∪ Acc)| / |H|, computed from the inaccessible region itself.
    angular_coverage : float
        Mean of the angular coverage c(p) over H ∖ D (NaN when not computed).
    grain_area, hull_area : float
        |D| and |H| (nominal units squared; voxel/pixel methods: of the discretized sets).
    rotations : int
        Number of distinct rotations sampled (after symmetry reduction).
    arc_segments : int or None
        Segments per full turn used for circular arcs (None: polygon without arcs / unknown).
    method : str
        ``"exact"``, ``"baseline"``, ``"fft"``, ...
    inaccessibility_bracket : tuple of float
        (lower, upper) estimate of the true I; the method documents what it means.
    seconds : float
        Wall time of the computation (s).
    voxel_size : float, optional
        Pixel/voxel size for grid methods (nominal units).
    accessible, inaccessible : shapely geometry, optional
        Acc ∩ H and H ∖ (D ∪ Acc).
    coverage_points : ndarray (m, 2), optional
        Sample points in H ∖ D of the angular-coverage field.
    coverage_values : ndarray (m,), optional
        c(p) at those points (fraction of the uniformly sampled rotations covering p).
    extra : dict
        Method-specific diagnostics (not part of :meth:`to_json`).
    """

    accessibility: float
    inaccessibility: float
    angular_coverage: float
    grain_area: float
    hull_area: float
    rotations: int
    arc_segments: int | None
    method: str
    inaccessibility_bracket: tuple[float, float]
    seconds: float
    voxel_size: float | None = None
    accessible: Any = None
    inaccessible: Any = None
    coverage_points: Any = None
    coverage_values: Any = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON fields as plain Python values (NaN becomes None)."""
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        out = {k: clean(getattr(self, k)) for k in JSON_KEYS}
        out["inaccessibility_bracket"] = [clean(float(x)) for x in self.inaccessibility_bracket]
        for k in ("accessibility", "inaccessibility", "angular_coverage", "grain_area", "hull_area", "seconds"):
            out[k] = clean(float(out[k])) if out[k] is not None else None
        out["rotations"] = int(self.rotations)
        if self.voxel_size is not None:
            out["voxel_size"] = float(self.voxel_size)
        return out

    def to_json(self, **kwargs) -> str:
        """JSON text with exactly :data:`JSON_KEYS` (and ``voxel_size`` if set)."""
        return json.dumps(self.to_dict(), **kwargs)
