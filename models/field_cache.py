"""The model geomagnetic field in the tangent frame, cached on a lattice, and its gradient.

:class:`FieldCache` evaluates :func:`inswind.models.geomagnetic.field_t` (WMM2025) at
tangent-frame positions (``t``: Earth-fixed ENU at the launch site, m) through a
trilinear interpolant on a coarse lattice, so that a factor graph asking for the field
at every keyframe and linearisation costs a few multiplications instead of a spherical
harmonic synthesis; :func:`field_gradient` is its position Jacobian. Pure functions of
the position and the epoch: no I/O, no clocks.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from inswind.models import earth, geomagnetic

__all__ = ["TangentOriginLike", "FieldCache", "field_gradient"]

FloatArray = NDArray[np.float64]


class TangentOriginLike(Protocol):
    """The launch-site origin of ``t`` (e.g. :class:`inswind.estimators.fgo.factors.
    TangentOrigin`): geodetic origin and the tangent -> geodetic conversion."""

    @property
    def lat0_rad(self) -> float: ...

    @property
    def lon0_rad(self) -> float: ...

    @property
    def h0_m(self) -> float: ...

    def geodetic(self, p_t: FloatArray) -> tuple[float, float, float]: ...



class FieldCache:
    """WMM field in ``t``, trilinearly interpolated on a lattice.

    ``b_t(p_t)`` interpolates :func:`inswind.models.geomagnetic.field_t` evaluated at the
    eight lattice nodes around ``p_t``; nodes are ``cell_h_m`` (5 km) apart horizontally
    and ``cell_v_m`` (5 km) vertically, each evaluated once and kept in a least-recently
    used cache of at most ``max_nodes`` (1024 nodes, ~0.4 MB), the corners of the last
    ``max_nodes / 8`` cells used kept stacked beside them (~0.1 MB).

    Accuracy: the main field is smooth on these scales (WMM's shortest wavelength, degree
    12, is ~3000 km; for a dipole the second derivative is ``~12 B / r^2`` radially, so
    ``12 B dz^2 / (8 r^2)`` ~ 0.05 nT at 5 km with ``B`` = 50 uT, 0.2 nT at 10 km); the
    test asserts < 0.1 nT against direct evaluation over +-150 km and 0-35 km. The
    interpolant is continuous: a nearest-node cache would jump at cell boundaries, and an
    error that changes along the path tilts the attitude the magnetometer factor infers
    (docs/fgo-error-model.md).

    Beyond ``lattice_m`` (1000 km, far outside any real sounding) from the launch site
    in any tangent coordinate the field is evaluated directly, one WMM call per request
    and nothing cached: a diverged estimate racing through new cells would otherwise
    evaluate several new nodes per keyframe. No position is clamped: a diverging INS
    estimate can put the sonde thousands of km away, and the field mismatch there is
    what lets a solver reject such an estimate. Memory is bounded by the LRU.

    With ``model="launch_site"`` the field is the launch-site WMM vector held constant in
    the local-level frame at the sonde, ``C_tn(p_t) b_n(origin)`` (see
    the factor graph's ``field_model``); it is evaluated directly (no lattice).
    """

    def __init__(self, origin: TangentOriginLike, decimal_year: float,
                 cell_h_m: float = 5000.0, cell_v_m: float = 5000.0,
                 max_nodes: int = 1024, model: str = "wmm",
                 lattice_m: float = 1_000_000.0) -> None:
        self._o = origin
        self._year = decimal_year
        self._cell = (float(cell_h_m), float(cell_h_m), float(cell_v_m))
        self._nodes: OrderedDict[tuple[int, int, int], FloatArray] = OrderedDict()
        self._max = max(8, int(max_nodes))
        # the eight corners of recently used cells, stacked (8, 3): one lookup and one
        # product per evaluation instead of eight node lookups (the batch evaluates the
        # field ~7000 times per initialisation pass)
        self._cells: OrderedDict[tuple[int, int, int], FloatArray] = OrderedDict()
        self._max_cells = max(1, self._max // 8)
        self._model = model
        self._lattice_m = float(lattice_m)
        self.evaluations = 0
        self._b_n0 = np.asarray(geomagnetic.geomagnetic_field(
            origin.lat0_rad, origin.lon0_rad, origin.h0_m, decimal_year).b_n_t, dtype=float)

    def __len__(self) -> int:
        """Lattice nodes held (at most ``max_nodes``)."""
        return len(self._nodes)

    def _node(self, key: tuple[int, int, int]) -> FloatArray:
        b = self._nodes.get(key)
        if b is not None:
            self._nodes.move_to_end(key)
            return b
        o = self._o
        centre = np.array([key[i] * self._cell[i] for i in range(3)])
        b = np.asarray(geomagnetic.field_t(centre, o.lat0_rad, o.lon0_rad, o.h0_m,
                                           self._year), dtype=float)
        self.evaluations += 1
        self._nodes[key] = b
        if len(self._nodes) > self._max:
            self._nodes.popitem(last=False)
        return b

    def b_t(self, p_t: FloatArray) -> FloatArray:
        """Field (tesla, resolved in ``t``) at the tangent-frame position ``p_t`` (m)."""
        p = np.asarray(p_t, dtype=float)
        if self._model == "launch_site":
            lat, lon, _ = self._o.geodetic(p)
            return np.asarray(earth.C_tn(lat, lon, self._o.lat0_rad, self._o.lon0_rad)
                              ) @ self._b_n0
        x, y, z = p.tolist()
        return self._b_t_xyz(x, y, z)

    def _b_t_xyz(self, x: float, y: float, z: float) -> FloatArray:
        """:meth:`b_t` of the WMM lattice at the tangent coordinates ``x, y, z`` (m)."""
        if max(abs(x), abs(y), abs(z)) > self._lattice_m:  # diverged: one direct call
            self.evaluations += 1
            o = self._o
            return np.asarray(geomagnetic.field_t(np.array([x, y, z]), o.lat0_rad,
                                                  o.lon0_rad, o.h0_m, self._year),
                              dtype=float)
        qx, qy, qz = x / self._cell[0], y / self._cell[1], z / self._cell[2]
        ix, iy, iz = math.floor(qx), math.floor(qy), math.floor(qz)
        fx, fy, fz = qx - ix, qy - iy, qz - iz
        cell = self._cells.get((ix, iy, iz))
        if cell is None:
            cell = np.array([self._node((ix + dx, iy + dy, iz + dz))
                             for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)])
            self._cells[(ix, iy, iz)] = cell
            if len(self._cells) > self._max_cells:
                self._cells.popitem(last=False)
        else:
            self._cells.move_to_end((ix, iy, iz))
        gx, gy, gz = 1.0 - fx, 1.0 - fy, 1.0 - fz
        w = np.array([gx * gy * gz, gx * gy * fz, gx * fy * gz, gx * fy * fz,
                      fx * gy * gz, fx * gy * fz, fx * fy * gz, fx * fy * fz])
        return w @ cell  # type: ignore[no-any-return]


def field_gradient(field: FieldCache, p_t: FloatArray, step_m: float = 5000.0) -> FloatArray:
    """``d b_t / d p_t`` (3 x 3, T/m) of the model field at ``p_t``: central differences
    over ``+-step_m`` along each ``t`` axis (one lattice cell of :class:`FieldCache`, over
    which its interpolant is linear per cell; the main field's curvature is ~0.05 nT over
    5 km). It holds both the rotation of the local level with position (``|b| / R``, ~8
    nT/km) and the field's own spatial gradient (a few nT/km)."""
    p = np.asarray(p_t, dtype=float)
    G = np.empty((3, 3))
    if field._model == "launch_site":
        for i in range(3):
            d = np.zeros(3)
            d[i] = step_m
            G[:, i] = (field.b_t(p + d) - field.b_t(p - d)) / (2.0 * step_m)
        return G
    # the lattice field at p +- step_m e_i from plain floats: the coordinates are those of
    # p + d and p - d (the zero components added and subtracted as numpy would)
    x, y, z = p.tolist()
    b = field._b_t_xyz
    h = 2.0 * step_m
    G[:, 0] = (b(x + step_m, y + 0.0, z + 0.0) - b(x - step_m, y - 0.0, z - 0.0)) / h
    G[:, 1] = (b(x + 0.0, y + step_m, z + 0.0) - b(x - 0.0, y - step_m, z - 0.0)) / h
    G[:, 2] = (b(x + 0.0, y + 0.0, z + step_m) - b(x - 0.0, y - 0.0, z - step_m)) / h
    return G
