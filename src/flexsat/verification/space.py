"""A campaign's dispersion space as the unit cube: the coordinates the search and the estimator move.

Every dispersion of a campaign draws a fixed number of values from its random stream (one for a scalar, four
for a random-axis attitude: three normals for the axis and one uniform for the angle, ...). The space gives
each draw a coordinate ``u`` in ``(0, 1)`` and replaces the random stream by :class:`UnitCubeGenerator`,
which turns the coordinates into the same draws by their inverse distribution functions: ``random`` and
``uniform(low, high)`` are ``low + (high - low) u``, ``normal(mean, std)`` is ``mean + std Phi^-1(u)``,
``integers(low, high)`` is ``low + floor((high - low) u)``, and the standard normals that the dispersions
normalise into a direction come as a uniform unit vector from one coordinate fewer
(:meth:`UnitCubeGenerator.standard_normal`). So a point ``u`` drawn
uniformly from the cube is a case drawn from the campaign's own distribution (the nominal density is 1 on the
cube), and a point chosen by an optimiser is an admissible case: every coordinate stays in the dispersion's
support (a truncated normal through its inverse CDF, an angle within its range, ...).

A dispersion *at nominal* is not applied: its fields keep the base scenario's values (the "fewest parameters
moved from nominal" of a minimal counterexample counts the dispersions that are applied).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri

__all__ = ["UnitCubeGenerator", "DispersionSpace", "U_EPS"]

#: Coordinates are clipped to ``[U_EPS, 1 - U_EPS]`` (the inverse normal CDF is infinite at 0 and 1).
U_EPS = 1e-12


class UnitCubeGenerator:
    """The subset of :class:`numpy.random.Generator` that the dispersions use, drawing from fixed coordinates.

    Raises ``IndexError`` when asked for more draws than it holds (a dispersion whose draw count changed).
    """

    def __init__(self, u):
        self.u = np.clip(np.asarray(u, dtype=float).ravel(), U_EPS, 1.0 - U_EPS)
        self.k = 0

    def _take(self, size):
        n = 1 if size is None else int(np.prod(size))
        if self.k + n > self.u.size:
            raise IndexError(f"the dispersion drew more than its {self.u.size} coordinate(s)")
        x = self.u[self.k: self.k + n]
        self.k += n
        return x, size

    @staticmethod
    def _shape(x, size):
        return float(x[0]) if size is None else x.reshape(size)

    def random(self, size=None):
        x, size = self._take(size)
        return self._shape(x.copy(), size)

    def uniform(self, low=0.0, high=1.0, size=None):
        x, size = self._take(size)
        return self._shape(low + (high - low) * x, size)

    def standard_normal(self, size=None):
        """A *direction*: the dispersions draw standard normals only to normalise them (a random axis, a rate
        direction: 3; a Haar quaternion: 4), so ``k`` normals are given as a unit vector uniform on the sphere
        from ``k - 1`` coordinates (``k = 3``: ``z = 2 a - 1``, longitude ``2 pi b``, Archimedes' equal-area
        map; ``k = 4``: Shoemake's three-uniform unit quaternion). The law after normalising is the same,
        and the map is one to one, so a set of directions is a compact set of the cube (the normals'
        coordinates would make it a cone through the cube's centre)."""
        k = 1 if size is None else int(np.prod(size))
        if k == 3:
            (a, b), _ = self._take(2)
            z = 2.0 * a - 1.0
            r = np.sqrt(max(0.0, 1.0 - z * z))
            v = np.array([r * np.cos(2.0 * np.pi * b), r * np.sin(2.0 * np.pi * b), z])
        elif k == 4:
            (u1, u2, u3), _ = self._take(3)
            v = np.array([np.sqrt(1.0 - u1) * np.sin(2.0 * np.pi * u2), np.sqrt(1.0 - u1) * np.cos(2.0 * np.pi * u2),
                          np.sqrt(u1) * np.sin(2.0 * np.pi * u3), np.sqrt(u1) * np.cos(2.0 * np.pi * u3)])
        else:
            raise ValueError(f"standard_normal({size}): the space maps 3 or 4 normals (a direction) only")
        return v.reshape(size) if size is not None else float(v[0])

    def normal(self, loc=0.0, scale=1.0, size=None):
        x, size = self._take(size)
        return self._shape(loc + scale * ndtri(x), size)

    def integers(self, low, high=None, size=None):
        if high is None:
            low, high = 0, low
        x, size = self._take(size)
        v = np.minimum(low + np.floor((high - low) * x), high - 1).astype(np.int64)
        return int(v[0]) if size is None else v.reshape(size)


class _Counter(UnitCubeGenerator):
    def __init__(self):
        super().__init__(np.full(4096, 0.7))  # normals 0.52: a finite, non-zero draw everywhere


@dataclass(frozen=True)
class DispersionSpace:
    """The unit cube of a campaign's dispersions: ``dim`` coordinates, ``slices[k]`` those of dispersion ``k``.

    ``labels[j]`` names coordinate ``j`` (``"attitude[0]"``, ...).
    """

    campaign: object
    names: tuple
    slices: tuple
    labels: tuple

    @property
    def dim(self) -> int:
        return len(self.labels)

    @classmethod
    def of(cls, campaign) -> "DispersionSpace":
        names, slices, labels = [], [], []
        j = 0
        scn = campaign.base
        for d in campaign.dispersions:
            g = _Counter()
            scn, _ = d.apply(scn, g)
            n = g.k
            names.append(d.name)
            slices.append((j, j + n))
            labels += [d.name if n == 1 else f"{d.name}[{i}]" for i in range(n)]
            j += n
        return cls(campaign, tuple(names), tuple(slices), tuple(labels))

    def case(self, u, nominal=frozenset()):
        """``(scenario, values)``: the base scenario with every dispersion not in ``nominal`` applied at the
        coordinates ``u`` (``values``: the ``disp.*`` columns of a campaign row)."""
        from flexsat.campaign.cases import DISP_PREFIX

        u = np.asarray(u, dtype=float)
        if u.shape != (self.dim,):
            raise ValueError(f"expected {self.dim} coordinates, got shape {u.shape}")
        scn = self.campaign.base
        values = {}
        for d, (i0, i1) in zip(self.campaign.dispersions, self.slices):
            if d.name in nominal:
                continue
            scn, vals = d.apply(scn, UnitCubeGenerator(u[i0:i1]))
            for suffix, v in vals.items():
                values[f"{DISP_PREFIX}{d.name}" + (f".{suffix}" if suffix else "")] = float(v)
        return scn, values

    def scenario(self, u, variant: str, nominal=frozenset(), name: str | None = None):
        """The exact scenario that variant ``variant`` runs at ``u`` (validated)."""
        from flexsat.config import validate_scenario

        scn, _ = self.case(u, nominal)
        scn = self.campaign.variant(variant).apply_to(scn)
        scn = dataclasses.replace(scn, name=name or f"{self.campaign.name}:{variant}")
        validate_scenario(scn)
        return scn
