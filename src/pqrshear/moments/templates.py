"""Templates: noiseless galaxies' moments and their shear derivatives at expansion points.

Lensing's area-preserving shear with reduced shear ``g`` maps the surface brightness to
``f_g(x) = f(A^-1 x)``, ``A = (1 - |g|^2)^-1/2 [[1 + g1, g2], [g2, 1 - g1]]`` (GalSim's
``Shear.getMatrix()``, acting on ``(u, v)``).  Its transform is ``I(A k)`` (``A`` is
symmetric) and, changing variables (``det A = 1``),

    M_a(g) = c sum_grid Phi_a(B k) I(k),   Phi_a = W F_a,   B = A^-1,

so the shear moves into the filter: the first and second derivatives in ``(g1, g2)`` are
further weighted sums of the same deconvolved transform (:func:`sheared_filters`).  At
each expansion point ``g_e`` the template is first shifted so that its sheared odd moments
vanish there; :func:`template_moments` differentiates about that fixed position, and a
template's stored derivatives are those of the re-centred template, whose centre moves
with ``g`` when it lacks inversion symmetry (:func:`centred_derivatives`).

A :class:`TemplateSet` keeps, for every template and expansion point, the six moments,
their gradient and Hessian in ``g``, and the shift that centres it; it is tied to its
weight (sigma, N) and its expansion points.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputFileError, OutputFileError, TemplateError
from ..observation import Observation
from .moments import KSigmaWeight, centroid_jacobian, deconvolved_transform

__all__ = ["TemplateSet", "sheared_filters", "template_moments", "template_from_kdata",
           "centred_derivatives", "block_edges",
           "MIN_TEMPLATES", "Orientation", "orientations", "orient_template"]

#: fewest templates a set may have by default (see docs/moments.md)
MIN_TEMPLATES = 200


def _shear_matrices(g1, g2):
    """``B = A^-1`` and its first and second derivatives in ``(g1, g2)``."""
    gsq = g1 * g1 + g2 * g2
    if not gsq < 1.0:
        raise TemplateError(f"expansion shear must have |g| < 1, got ({g1}, {g2})", (g1, g2))
    gam = 1.0 / np.sqrt(1.0 - gsq)
    gvec = np.array([g1, g2])
    dgam = gvec * gam ** 3
    d2gam = np.eye(2) * gam ** 3 + 3.0 * np.outer(gvec, gvec) * gam ** 5
    M0 = np.array([[1.0 - g1, -g2], [-g2, 1.0 + g1]])
    dM0 = np.array([[[-1.0, 0.0], [0.0, 1.0]], [[0.0, -1.0], [-1.0, 0.0]]])
    B = gam * M0
    dB = np.stack([dgam[i] * M0 + gam * dM0[i] for i in range(2)])
    d2B = np.empty((2, 2, 2, 2))
    for i in range(2):
        for j in range(2):
            d2B[i, j] = d2gam[i, j] * M0 + dgam[i] * dM0[j] + dgam[j] * dM0[i]
    return B, dB, d2B


def sheared_filters(ku, kv, weight: KSigmaWeight, g=(0.0, 0.0)):
    """``Phi_a(B(g) k)`` and its first and second derivatives in ``g``.

    Returns
    -------
    phi : ndarray (6, n)
        The filters of ``M_F, M_R, M_+, M_x, M_X, M_Y`` (the odd ones without ``i``).
    dphi : ndarray (6, 2, n)
    d2phi : ndarray (6, 2, 2, n)
    """
    B, dB, d2B = _shear_matrices(float(g[0]), float(g[1]))
    k = np.stack([ku, kv])                          # (2, n)
    q = B @ k
    dq = np.einsum("iab,bn->ian", dB, k)            # (2, 2, n): derivative i, component a
    d2q = np.einsum("ijab,bn->ijan", d2B, k)
    qu, qv = q
    s = qu * qu + qv * qv
    a = weight.sigma ** 2 / (2.0 * weight.N)
    N = weight.N
    base = np.clip(1.0 - a * s, 0.0, None)
    W = base ** N
    W1 = -N * a * base ** (N - 1)
    W2 = N * (N - 1) * a * a * base ** (N - 2)
    n = qu.size
    zero, one = np.zeros(n), np.ones(n)
    # polynomial factors, their gradients (2, n) and Hessians (2, 2)
    P = np.stack([one, s, qu * qu - qv * qv, 2.0 * qu * qv, qu, qv])
    gP = np.stack([np.stack([zero, zero]), 2.0 * q, np.stack([2.0 * qu, -2.0 * qv]),
                   np.stack([2.0 * qv, 2.0 * qu]), np.stack([one, zero]),
                   np.stack([zero, one])])                               # (6, 2, n)
    HP = np.zeros((6, 2, 2))
    HP[1] = 2.0 * np.eye(2)
    HP[2] = np.diag([2.0, -2.0])
    HP[3] = np.array([[0.0, 2.0], [2.0, 0.0]])
    phi = W * P
    grad = 2.0 * W1 * q[None] * P[:, None] + W * gP                      # (6, 2, n)
    hess = (4.0 * W2 * P)[:, None, None] * q[None, :, None] * q[None, None, :]
    hess = hess + (2.0 * W1 * P)[:, None, None] * np.eye(2)[None, :, :, None]
    qg = q[None, :, None] * gP[:, None, :]                               # (6, a, b, n)
    hess = hess + 2.0 * W1 * (qg + np.swapaxes(qg, 1, 2))
    hess = hess + W * HP[:, :, :, None]
    dphi = np.einsum("xan,ian->xin", grad, dq)
    d2phi = (np.einsum("ian,xabn,jbn->xijn", dq, hess, dq)
             + np.einsum("xan,ijan->xijn", grad, d2q))
    return phi, dphi, d2phi


def _filters_at(kd, weight, g):
    key = ("sheared", weight.sigma, weight.N, float(g[0]), float(g[1]))
    out = kd.extra.get(key)
    if out is None:
        out = kd.extra[key] = sheared_filters(kd.ku, kd.kv, weight, g)
    return out


def template_moments(kd, weight: KSigmaWeight, g=(0.0, 0.0), shift=(0.0, 0.0),
                     derivatives: bool = True):
    """Moments of the template sheared by ``g`` and their ``g``-derivatives.

    ``shift`` moves the *unsheared* template's origin (phase ``exp(i k.shift)``); the shear
    acts about that origin.

    Returns
    -------
    m (6,), dm (6, 2), d2m (6, 2, 2)
        (``dm, d2m`` are None without ``derivatives``.)
    """
    Ik = kd.I * np.exp(1j * (kd.ku * shift[0] + kd.kv * shift[1]))
    phi, dphi, d2phi = _filters_at(kd, weight, g)
    if not derivatives:
        m = np.empty(6)
        m[:4] = kd.c * (phi[:4] @ Ik.real)
        m[4:] = -kd.c * (phi[4:] @ Ik.imag)
        return m, None, None
    part = np.concatenate([np.repeat(Ik.real[None], 4, 0), np.repeat(-Ik.imag[None], 2, 0)])
    m = kd.c * np.einsum("xn,xn->x", phi, part)
    dm = kd.c * np.einsum("xin,xn->xi", dphi, part)
    d2m = kd.c * np.einsum("xijn,xn->xij", d2phi, part)
    return m, dm, d2m


def _centre_template(kd, weight, g, max_iter=30, tol=1e-12):
    """The unsheared shift ``y`` that puts the template's odd moments at ``g`` to zero."""
    B, _, _ = _shear_matrices(float(g[0]), float(g[1]))
    x0 = np.zeros(2)   # shift of the sheared image
    scale = 1.0 / weight.kmax
    for _ in range(max_iter):
        y = B @ x0
        m, _, _ = template_moments(kd, weight, g, y, derivatives=False)
        jac = centroid_jacobian(m[:4])
        step = np.linalg.solve(jac, m[4:])
        x0 = x0 - step
        if np.hypot(*step) < tol * scale:
            return B @ x0, True
    return B @ x0, False


def _shift_derivatives(kd, weight, g, shift):
    """First and second derivatives of the six moments at ``g`` in the unsheared shift
    ``y`` (a translation multiplies the transform by ``exp(i k.y)``, so each derivative is
    a factor ``i k_a``), and the mixed ``g``-``y`` derivatives: ``m_y (6, 2)``,
    ``m_yy (6, 2, 2)``, ``m_gy (6, 2, 2)`` (index order: moment, g, y)."""
    Ik = kd.I * np.exp(1j * (kd.ku * shift[0] + kd.kv * shift[1]))
    phi, dphi, _ = _filters_at(kd, weight, g)
    k = np.stack([kd.ku, kd.kv])
    Iy = 1j * k * Ik                                   # (2, n)
    Iyy = -k[:, None] * k[None, :] * Ik                # (2, 2, n)
    even, odd = slice(0, 4), slice(4, 6)
    m_y = np.empty((6, 2))
    m_gy = np.empty((6, 2, 2))
    m_yy = np.empty((6, 2, 2))
    m_y[even] = kd.c * np.einsum("xn,an->xa", phi[even], Iy.real)
    m_y[odd] = -kd.c * np.einsum("xn,an->xa", phi[odd], Iy.imag)
    m_gy[even] = kd.c * np.einsum("xin,an->xia", dphi[even], Iy.real)
    m_gy[odd] = -kd.c * np.einsum("xin,an->xia", dphi[odd], Iy.imag)
    m_yy[even] = kd.c * np.einsum("xn,abn->xab", phi[even], Iyy.real)
    m_yy[odd] = -kd.c * np.einsum("xn,abn->xab", phi[odd], Iyy.imag)
    return m_y, m_yy, m_gy


def centred_derivatives(kd, weight: KSigmaWeight, g, shift):
    """Moments at ``g`` about the centring ``shift`` and the shear derivatives of the
    moments of the *re-centred* template: the shift ``y(g)`` that keeps its odd moments at
    zero moves with ``g`` (implicit function theorem, ``dy/dg = -G_y^-1 G_g`` with ``G``
    the odd moments), which adds ``m_y dy/dg`` to the gradient and the corresponding terms
    to the Hessian.  For a template with inversion symmetry ``G_g = 0`` and nothing
    changes; for one without (knots, lopsided disks) the targets, which are centred at
    every shear, follow these derivatives.

    Returns
    -------
    m (6,), dm (6, 2), d2m (6, 2, 2)
        The odd rows of ``dm`` and ``d2m`` vanish (to rounding).
    """
    m, F_g, F_gg = template_moments(kd, weight, g, shift)
    m_y, m_yy, m_gy = _shift_derivatives(kd, weight, g, shift)
    det = np.linalg.det(m_y[4:])
    if not (np.isfinite(det) and abs(det) > 1e-300):
        raise TemplateError("a template's odd moments do not change with its position "
                            "(singular centroid Jacobian): it cannot be centred", det)
    G_y_inv = np.linalg.inv(m_y[4:])
    dy = -G_y_inv @ F_g[4:]                                            # (a, i)
    dm = F_g + m_y @ dy
    mixed = np.einsum("xia,aj->xij", m_gy, dy)
    second = (F_gg + mixed + mixed.transpose(0, 2, 1)
              + np.einsum("xab,ai,bj->xij", m_yy, dy, dy))
    d2y = -np.einsum("ab,bij->aij", G_y_inv, second[4:])
    d2m = second + np.einsum("xa,aij->xij", m_y, d2y)
    return m, dm, d2m


def template_from_kdata(kd, weight: KSigmaWeight, points):
    """Moments, derivatives and centring shift of one template at every expansion point
    (the derivatives those of the re-centred template: :func:`centred_derivatives`).

    Returns
    -------
    m (E, 6), dm (E, 6, 2), d2m (E, 6, 2, 2), shift (E, 2), ok (bool)
    """
    points = np.asarray(points, dtype=np.float64)
    E = len(points)
    m = np.empty((E, 6))
    dm = np.empty((E, 6, 2))
    d2m = np.empty((E, 6, 2, 2))
    shift = np.empty((E, 2))
    ok = True
    for e, g in enumerate(points):
        y, conv = _centre_template(kd, weight, g)
        ok &= conv
        m[e], dm[e], d2m[e] = centred_derivatives(kd, weight, g, y)
        shift[e] = y
    return m, dm, d2m, shift, ok


def centroid_log_density(m, dm, d2m):
    """``-ln D``, ``D = M_R^2 - M_+^2 - M_x^2``, with its shear gradient and Hessian, from
    moments ``m (..., 6)`` and their derivatives ``dm (..., 6, 2)``, ``d2m (..., 6, 2, 2)``
    (see :meth:`TemplateSet.centroid_log_density`)."""
    sign = np.array([1.0, -1.0, -1.0])
    e, de, d2e = m[..., 1:4], dm[..., 1:4, :], d2m[..., 1:4, :, :]
    D = np.einsum("...a,a,...a->...", e, sign, e)
    if not np.all(D > 0):
        raise TemplateError("a template's centroid Jacobian is not positive definite "
                            "(M_R^2 <= M_+^2 + M_x^2)", int(np.sum(~(D > 0))))
    dD = 2.0 * np.einsum("...a,a,...ai->...i", e, sign, de)
    d2D = 2.0 * (np.einsum("...ai,a,...aj->...ij", de, sign, de)
                 + np.einsum("...a,a,...aij->...ij", e, sign, d2e))
    lw = -np.log(D)
    dlw = -dD / D[..., None]
    d2lw = -d2D / D[..., None, None] + dD[..., :, None] * dD[..., None, :] / (
        D[..., None, None] ** 2)
    return lw, dlw, d2lw


@dataclass(frozen=True)
class Orientation:
    """A copy of a template turned by ``theta`` (counter-clockwise in ``(u, v)``), after a
    parity flip ``v -> -v`` when ``parity``: the copy is ``f(P^p R^-1 x)``.

    Sheared by ``g`` the copy is the orientation of the template sheared by
    ``g' = L g`` (:attr:`shear_map`); its moments are ``T m(g')`` (:attr:`moment_map`), its
    derivatives ``T dm L`` and ``L^T T d2m L``, its centring shift ``R P^p y'``
    (:attr:`shift_map`); docs/moments.md derives them.
    """

    theta: float
    parity: bool = False

    @staticmethod
    def _rot(angle):
        c, s = np.cos(angle), np.sin(angle)
        return np.array([[c, -s], [s, c]])

    @property
    def _flip(self):
        return np.diag([1.0, -1.0]) if self.parity else np.eye(2)

    @property
    def shear_map(self) -> np.ndarray:
        """``L`` (2, 2): the template's shear ``g' = L g`` behind the copy's shear ``g``."""
        return self._flip @ self._rot(-2.0 * self.theta)

    @property
    def moment_map(self) -> np.ndarray:
        """``T`` (6, 6) on ``M_F, M_R, M_+, M_x, M_X, M_Y``: spin 0, 2 and 1 turned by
        0, 2 theta and theta, after ``M_x, M_Y -> -M_x, -M_Y`` for the parity flip."""
        T = np.eye(6)
        T[2:4, 2:4] = self._rot(2.0 * self.theta) @ self._flip
        T[4:6, 4:6] = self._rot(self.theta) @ self._flip
        return T

    @property
    def shift_map(self) -> np.ndarray:
        """``R P^p`` (2, 2): the copy's centring shift from the template's."""
        return self._rot(self.theta) @ self._flip


def orientations(n_rot: int = 1, parity: bool = False) -> list[Orientation]:
    """``n_rot`` turns by ``pi j / n_rot`` (a turn by pi leaves the even moments alone),
    each also parity-flipped when ``parity``."""
    if int(n_rot) != n_rot or n_rot < 1:
        raise TemplateError(f"n_rot must be a positive integer, got {n_rot}", n_rot)
    return [Orientation(np.pi * j / n_rot, p) for p in ((False, True) if parity else (False,))
            for j in range(int(n_rot))]


def orient_template(orientation: Orientation, m, dm, d2m, shift):
    """The copy's moments, derivatives and shift at ``g`` from the template's at ``L g``.

    Arrays carry the template's quantities with any leading axes: ``m (..., 6)``,
    ``dm (..., 6, 2)``, ``d2m (..., 6, 2, 2)``, ``shift (..., 2)``.
    """
    T, L, S = orientation.moment_map, orientation.shear_map, orientation.shift_map
    return (np.einsum("ab,...b->...a", T, m),
            np.einsum("ab,...bj,ji->...ai", T, dm, L),
            np.einsum("ab,...bjk,ji,kl->...ail", T, d2m, L, L),
            np.einsum("ab,...b->...a", S, shift))


def block_edges(n: int, n_blocks: int) -> np.ndarray:
    """The ``n_blocks + 1`` edges of ``n_blocks`` consecutive blocks of (nearly) equal size
    of ``n`` templates: block ``j`` is ``[edges[j], edges[j + 1])`` (the one definition of
    :meth:`TemplateSet.block` and of the template jackknife's groups)."""
    if not 1 <= n_blocks <= n:
        raise TemplateError(f"{n_blocks} blocks of {n} templates: need 1 <= blocks <= "
                            f"{n} (the number of templates)", n_blocks)
    return np.arange(n_blocks + 1, dtype=np.int64) * n // n_blocks


def _radius_factor(points) -> float:
    gmax = float(np.max(np.hypot(points[:, 0], points[:, 1]))) if len(points) else 0.0
    # the largest stretch of B^-1 = A: (1 + |g|) / sqrt(1 - |g|^2), plus a grid cell
    return (1.0 + gmax) / np.sqrt(1.0 - gmax * gmax) * 1.02


@dataclass
class TemplateSet:
    """Noiseless templates' moments and their shear derivatives at expansion points.

    Attributes
    ----------
    weight : KSigmaWeight
        The weight they were measured with (a target must use the same).
    points : ndarray (E, 2)
        Expansion shears.
    m : ndarray (n, E, 6)
        ``M_F, M_R, M_+, M_x, M_X, M_Y`` of each template sheared by each point, centred
        there (``M_X = M_Y = 0``).
    dm : ndarray (n, E, 6, 2)
        Their gradient in ``(g1, g2)``.
    d2m : ndarray (n, E, 6, 2, 2)
        Their Hessian.
    shift : ndarray (n, E, 2)
        The shift of the unsheared template that centres it at each point.
    log_weight : ndarray (n,), optional
        Log of each template's weight in the population (default: all equal).  A set drawn
        from another distribution than the population's (for example fluxes spread
        wider to cover bright targets) carries the importance weights ``p / q`` here;
        stored normalised to a mean weight of one.
    """

    weight: KSigmaWeight
    points: np.ndarray
    m: np.ndarray
    dm: np.ndarray
    d2m: np.ndarray
    shift: np.ndarray
    log_weight: np.ndarray | None = None

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=np.float64)
        n, E = self.m.shape[:2]
        lw = np.zeros(n) if self.log_weight is None else np.asarray(self.log_weight,
                                                                    dtype=np.float64)
        if lw.shape != (n,) or not np.all(np.isfinite(lw)):
            raise TemplateError(f"TemplateSet.log_weight must be {n} finite numbers",
                                lw.shape)
        if n:
            top = lw.max()
            lw = lw - (top + np.log(np.mean(np.exp(lw - top))))
        self.log_weight = lw
        shapes = {"m": (n, E, 6), "dm": (n, E, 6, 2), "d2m": (n, E, 6, 2, 2),
                  "shift": (n, E, 2)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise TemplateError(f"TemplateSet.{name} must have shape {shape}, got "
                                    f"{getattr(self, name).shape}", name)
        if self.points.shape != (E, 2):
            raise TemplateError(f"TemplateSet.points must have shape ({E}, 2), got "
                                f"{self.points.shape}", self.points.shape)

    def __len__(self) -> int:
        return self.m.shape[0]

    @property
    def centroid_jacobian(self) -> np.ndarray:
        """``d(M_X, M_Y) / d(shift)`` of each template at each point, (n, E, 2, 2): the
        density of the centroid condition per unit area of translation."""
        mr, mp, mx = self.m[..., 1], self.m[..., 2], self.m[..., 3]
        out = np.empty(self.m.shape[:2] + (2, 2))
        out[..., 0, 0] = -0.5 * (mr + mp)
        out[..., 0, 1] = out[..., 1, 0] = -0.5 * mx
        out[..., 1, 1] = -0.5 * (mr - mp)
        return out

    def centroid_log_density(self):
        """``-ln D`` of each template at each point and its gradient and Hessian in ``g``.

        ``D = M_R^2 - M_+^2 - M_x^2 = 4 det(d(M_X, M_Y)/d(shift))``: the template's
        translations that satisfy the centroid condition within the odd moments' noise
        cover an area ``1/|det|`` (``docs/moments.md``, Centroid condition), so each
        template's likelihood carries the factor ``1/D``, which changes with shear.

        Returns
        -------
        lw (n, E), dlw (n, E, 2), d2lw (n, E, 2, 2)
        """
        return centroid_log_density(self.m, self.dm, self.d2m)

    def require(self, n_min: int = MIN_TEMPLATES) -> TemplateSet:
        """Self, or :class:`TemplateError` when it has fewer than ``n_min`` templates."""
        if len(self) < n_min:
            raise TemplateError(f"the template set has {len(self)} templates; at least "
                                f"{n_min} are needed (build more from the deep sample)",
                                len(self))
        return self

    def check_compatible(self, weight: KSigmaWeight, points) -> None:
        """:class:`TemplateError` unless ``weight`` and ``points`` are the set's own."""
        if (weight.sigma, weight.N) != (self.weight.sigma, self.weight.N):
            raise TemplateError(f"the templates were measured with weight sigma "
                                f"{self.weight.sigma}, N {self.weight.N}; the targets use "
                                f"sigma {weight.sigma}, N {weight.N}", weight)
        points = np.asarray(points, dtype=np.float64)
        if points.shape != self.points.shape or not np.allclose(points, self.points,
                                                                rtol=0, atol=1e-12):
            raise TemplateError("the templates were built at other expansion points "
                                f"({self.points.tolist()}) than asked for "
                                f"({points.tolist()}); rebuild them at these", points)

    # building -----------------------------------------------------------------------
    @classmethod
    def from_observations(cls, observations, weight: KSigmaWeight, points,
                          n_min: int = MIN_TEMPLATES, n_rot: int = 1,
                          parity: bool = False) -> TemplateSet:
        """Templates from noiseless (or deep) stamps with their PSFs.

        With ``n_rot > 1`` or ``parity`` each stamp gives the copies of
        :func:`orientations` (``n_rot * (1 + parity)`` templates, consecutive), computed
        exactly from its transform: each copy's moments at the expansion points are the
        template's at the mapped points, turned (:func:`orient_template`).  The set is
        then isotropic to the order ``n_rot`` allows (BFD's rotated templates).  ``n_min``
        counts all copies.

        Stamps with flags from :func:`~pqrshear.moments.deconvolved_transform` or whose
        centring fails are refused with their index and reason.
        """
        copies = orientations(n_rot, parity)
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2:
            raise TemplateError(f"points must have shape (E, 2), got {points.shape}", points)
        maps = [points @ o.shear_map.T for o in copies]
        rf = _radius_factor(np.concatenate(maps))
        rows, cache, grids = [], {}, {}
        for i, obs in enumerate(observations):
            kd = deconvolved_transform(obs, weight, radius_factor=rf, psf_cache=cache)
            # stamps on one grid share their (sheared) filters
            gkey = (obs.shape, obs.jacobian.astuple()[2:])
            kd.extra = grids.setdefault(gkey, kd.extra)
            if kd.flags:
                raise TemplateError(f"template {i} cannot be used: {kd.message}", i)
            for o, pts in zip(copies, maps, strict=True):
                m, dm, d2m, shift, ok = template_from_kdata(kd, weight, pts)
                if not ok:
                    raise TemplateError(f"template {i}: its centroid moments could not be "
                                        "brought to zero", i)
                rows.append(orient_template(o, m, dm, d2m, shift))
        if not rows:
            raise TemplateError(f"no templates given; at least {n_min} are needed", 0)
        out = cls(weight, points, *(np.stack([r[k] for r in rows]) for k in range(4)))
        return out.require(n_min)

    @classmethod
    def from_galsim(cls, profiles, psf, weight: KSigmaWeight, points, scale: float = 1.0,
                    stamp_size: int = 48, n_min: int = MIN_TEMPLATES,
                    gsparams=None, n_rot: int = 1, parity: bool = False) -> TemplateSet:
        """Templates drawn noiselessly by GalSim: each profile convolved with ``psf``,
        drawn with its pixel on a ``stamp_size`` stamp of pixel ``scale``; the PSF image
        is drawn with its pixel too.  ``n_rot``, ``parity``: as in
        :meth:`from_observations`."""
        observations = list(galsim_observations(profiles, psf, scale, stamp_size, gsparams))
        return cls.from_observations(observations, weight, points, n_min=n_min,
                                     n_rot=n_rot, parity=parity)

    def with_rotations(self, n_rot: int, parity: bool = False) -> TemplateSet:
        """The set with every template's :func:`orientations` (copies consecutive), from the
        stored moments alone.

        Exact only where each copy's mapped points ``L g_e`` are expansion points of the
        set (for example ``n_rot = 2`` and the parity flip with points on the g1 axis);
        otherwise :class:`TemplateError`: build with
        ``from_observations(..., n_rot=, parity=)``, which evaluates the mapped points.
        """
        copies = orientations(n_rot, parity)
        parts = []
        for o in copies:
            mapped = self.points @ o.shear_map.T
            dist = np.abs(mapped[:, None, :] - self.points[None, :, :]).max(axis=2)
            idx = dist.argmin(axis=1)
            if not np.all(dist[np.arange(len(idx)), idx] < 1e-12):
                raise TemplateError(
                    f"a turn by {np.degrees(o.theta):.4g} deg"
                    f"{' with parity' if o.parity else ''} maps the expansion points "
                    f"{self.points.tolist()} to {mapped.tolist()}, which the set does not "
                    "hold; build the rotations with from_observations(n_rot=..., "
                    "parity=...)", (n_rot, parity))
            parts.append(orient_template(o, self.m[:, idx], self.dm[:, idx],
                                         self.d2m[:, idx], self.shift[:, idx]))
        # template-major: copies of one template consecutive
        stack = [np.stack([p[k] for p in parts], axis=1) for k in range(4)]
        n = len(self) * len(copies)
        return TemplateSet(self.weight, self.points,
                           *(a.reshape((n,) + a.shape[2:]) for a in stack),
                           log_weight=np.repeat(self.log_weight, len(copies)))

    @classmethod
    def concatenate(cls, sets) -> TemplateSet:
        """One set of several built with the same weight at the same expansion points (in
        order, each set's population weights kept relative to its own mean).

        Raises
        ------
        TemplateError
            No set, or sets of other weights or points (naming which).
        """
        sets = list(sets)
        if not sets:
            raise TemplateError("no template sets to concatenate", 0)
        first = sets[0]
        for i, ts in enumerate(sets[1:], 1):
            try:
                ts.check_compatible(first.weight, first.points)
            except TemplateError as exc:
                raise TemplateError(f"template set {i} cannot join set 0: {exc.message}",
                                    i) from None
        arrays = [np.concatenate([getattr(ts, k) for ts in sets])
                  for k in ("m", "dm", "d2m", "shift", "log_weight")]
        return cls(first.weight, first.points, *arrays[:4], log_weight=arrays[4])

    def block(self, j: int, n_blocks: int) -> TemplateSet:
        """Block ``j`` of ``n_blocks`` consecutive blocks of (nearly) equal size, a set of
        its own (its population weights renormalised to a mean of one).  A set built
        template-major (each galaxy's turns consecutive) keeps a galaxy's copies in one
        block when ``n_blocks`` divides the number of galaxies."""
        n = len(self)
        if not 0 <= j < n_blocks:
            raise TemplateError(f"block {j} of {n_blocks}: need 0 <= j < n_blocks", (j, n_blocks))
        lo, hi = block_edges(n, n_blocks)[j:j + 2]
        return TemplateSet(self.weight, self.points, self.m[lo:hi], self.dm[lo:hi],
                           self.d2m[lo:hi], self.shift[lo:hi],
                           log_weight=self.log_weight[lo:hi])

    # files ------------------------------------------------------------------------------
    def write(self, path, overwrite: bool = False) -> None:
        """Write to a FITS file (refuses to replace an existing one unless ``overwrite``)."""
        from astropy.io import fits

        path = os.fspath(path)
        if os.path.exists(path) and not overwrite:
            raise OutputFileError(f"{path} exists; pass overwrite=True to replace it", path)
        hdr = fits.Header()
        hdr["PQRKIND"] = ("moment-templates", "pqrshear Fourier-moment template set")
        hdr["WSIGMA"] = (self.weight.sigma, "k-sigma weight sigma (sky units)")
        hdr["WN"] = (self.weight.N, "k-sigma weight power N")
        hdr["NTEMPL"] = (len(self), "number of templates")
        hdr["MDERIV"] = ("centred", "shear derivatives of the re-centred template")
        hdus = [fits.PrimaryHDU(header=hdr)]
        for name in ("points", "m", "dm", "d2m", "shift", "log_weight"):
            hdus.append(fits.ImageHDU(np.ascontiguousarray(getattr(self, name)),
                                      name=name.upper()))
        tmp = f"{path}.tmp-{os.getpid()}"
        fits.HDUList(hdus).writeto(tmp, overwrite=True)
        os.replace(tmp, path)

    @classmethod
    def read(cls, path) -> TemplateSet:
        """Read a set written by :meth:`write`."""
        from astropy.io import fits

        path = os.fspath(path)
        try:
            with fits.open(path) as hdul:
                hdr = hdul[0].header
                if hdr.get("PQRKIND") != "moment-templates":
                    raise InputFileError(f"{path} is not a pqrshear moment-template file "
                                         "(no PQRKIND = moment-templates)", path)
                arrays = {n: np.array(hdul[n.upper()].data, dtype=np.float64)
                          for n in ("points", "m", "dm", "d2m", "shift")}
                # sets written before template weights existed are unweighted
                arrays["log_weight"] = (np.array(hdul["LOG_WEIGHT"].data, dtype=np.float64)
                                        if "LOG_WEIGHT" in hdul else None)
                weight = KSigmaWeight(sigma=float(hdr["WSIGMA"]), N=int(hdr["WN"]))
        except (OSError, KeyError) as exc:
            if isinstance(exc, InputFileError):
                raise
            raise InputFileError(f"cannot read the template set {path}: {exc}", path) from exc
        return cls(weight, arrays["points"], arrays["m"], arrays["dm"], arrays["d2m"],
                   arrays["shift"], log_weight=arrays["log_weight"])


def galsim_observations(profiles, psf, scale, stamp_size, gsparams=None):
    """Noiseless :class:`Observation` of each GalSim profile convolved with ``psf``."""
    import galsim

    psf_img = psf.drawImage(nx=stamp_size, ny=stamp_size, scale=scale).array
    jac_kw = dict(scale=scale)
    from ..jacobian import Jacobian

    jac = Jacobian.centred((stamp_size, stamp_size), **jac_kw)
    psf_obs = Observation(psf_img, jacobian=jac)
    for prof in profiles:
        obj = galsim.Convolve([prof, psf], gsparams=gsparams)
        img = obj.drawImage(nx=stamp_size, ny=stamp_size, scale=scale).array
        yield Observation(img, jacobian=jac, psf=psf_obs)
