"""Registering the real part: the real surface fitted to what the probe touched.

    plan_probes(mesh, loops, max_points=60, beyond_mm=1.0) -> ProbePlan   (slicing.probe_plan)
    fit_registration(plan, measured, tolerance_mm=0.3, max_shift_mm=3.0) -> Registration
    reg.apply_mesh(mesh) -> the real surface;  reg.apply_points(points) -> points on it

Frames. Everything here is in the part (mesh) frame of the job, the frame its mesh and boundary
are drawn in. The real part, as the probe finds it, is described in that same frame: a probe's
trigger position turned into the part frame by forward kinematics with the job's *nominal*
placement. The fit is then a map nominal -> real within the part frame,

    x_real = R (x + d(x) n(x)) + t

R, t the rigid pose (rotation about the origin of the part frame), n(x) the nominal mesh's
outward unit normal, d(x) the deviation field along it (mm, outward positive).

Slicing on the real surface: the caller slices ``reg.apply_mesh(mesh)`` with loops
``[reg.apply_points(l) for l in loops]`` (``corrected_inputs`` does both), and makes the G-code
with the job's nominal placement on that same corrected mesh (its collision model and its
verify too). Nothing else in slicing/ knows about registration: one layer and every skin layer
ride on whatever surface they are given.

The fit: a robust (Huber-weighted, iteratively reweighted) least squares of the touches'
normal distances to the nominal surface near the planned points (taken to second order: the
plan carries each point's bending), in which a pose direction the surface cannot tell (a dome
turned about its own axis) stays at zero; then a thin-plate spline of the normal residuals with
its smoothing chosen by leave-one-out, which also finds the odd bad touch (a probe point its
neighbours do not predict) and sets it aside. Method, figures: docs/calibration.md.

Beyond the brief's interface: the plan has its own module, ``slicing.probe_plan`` (where to
touch is not how to fit); ``ProbePlan.hessians`` (optional; None: tangent planes),
``ProbePlan.to_json``/``from_json``, ``Registration.deviation(x)`` and ``rigid(x)``, and
``corrected_inputs(reg, mesh, loops)``; the report also holds ``outliers``, ``fit_rms_mm`` and
``rigid_rms_mm``, and ``rms_mm``/``max_mm`` are leave-one-out misses.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .errors import RegistrationError
from .probe_plan import MIN_POINTS, ProbePlan

TOLERANCE_MM = 0.3      # the most the real surface may stand off the mesh once the pose is fitted
HUBER = 1.345           # of the residuals' robust spread: the Huber weight's knee
SCALE_FLOOR = 0.005     # mm: the least spread Huber assumes (probe repeatability is ~3 µm)
ICP_ITER = 60
DAMPING = 1e-2          # of one touch's weight: how much each step of the pose fit is held back
UNSEEN_MM2 = 1e-3       # mm²: a pose direction the touches tell less than this of stays put
ICP_STEP = 1e-7         # mm (and rad at 1 mm): updates smaller than this end the fit
OUTLIER_MM = 0.04       # mm: a touch its neighbours miss by less than this is never an outlier
OUTLIER_SPREAD = 6.0    # ... nor by less than this many robust spreads of the others' misses
BEYOND_SLACK = 2.5      # ... times more for a point beyond the boundary (an extrapolation)
MAX_OUTLIER_SHARE = 0.05  # of the touches, at most this many (and at least one) may be outliers
FADE = (1.0, 3.0)       # of the probe spacing: beyond the probes the deviation fades out, from
                        # this far from the nearest to zero at this far (the rigid pose stays)


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _rot(w):
    """Rodrigues: the rotation by the vector w (rad)."""
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    K = _skew(w / th)
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _robust_scale(r):
    return max(1.4826 * float(np.median(np.abs(r - np.median(r)))), SCALE_FLOOR)


def _against_surface(R, t, p, n, H, m):
    """The touches m against the nominal surface under the pose: per touch its normal residual
    (outward positive), where it lies on the surface (its foot) and the surface's normal there
    (not unit: first order)."""
    q = (m - t) @ R          # R^T (m - t): the touches in the nominal frame
    d = q - p
    along = np.einsum("ij,ij->i", d, n)
    u = d - along[:, None] * n
    Hu = np.einsum("nij,nj->ni", H, u)
    bend = 0.5 * np.einsum("ni,ni->n", u, Hu)
    r = along - bend
    return r, p + u + bend[:, None] * n, n - Hu


def _rigid(p, n, H, m):
    """Pose (R, t) putting the nominal surface (the planned points, normals and bending) through
    the touches m, Huber-reweighted against an outlier."""
    centre = p.mean(axis=0)
    # The pose in terms of the motion it gives the region's points: a rotation scaled by the
    # region's reach. Each step is damped (Levenberg-Marquardt) as if DAMPING's share of one
    # touch held the region still, and takes no part in a direction whose millimetre of motion
    # changes the touches' squared misses by less than UNSEEN_MM2 (the probe's own noise over
    # a hundred touches): a pose the surface cannot tell from another (a dome turned about its
    # own axis) stays at zero, rather than run off on the mesh's facets or the warp's pull.
    reach = max(float(np.sqrt(np.mean(np.sum((p - centre) ** 2, axis=1)))), 1e-6)
    unscale = np.r_[np.full(3, 1.0 / reach), np.ones(3)]
    R, t = np.eye(3), np.zeros(3)
    for _ in range(ICP_ITER):
        r, foot, ne = _against_surface(R, t, p, n, H, m)
        s = _robust_scale(r)
        w = np.minimum(1.0, HUBER * s / np.maximum(np.abs(r), 1e-300))
        # x -> c + (I + [ω]) (x - c) + τ moves the surface at the foot by ne·τ + ((foot - c) × ne)·ω
        J = np.hstack([np.cross(foot - centre, ne), ne]) * unscale
        ev, V = np.linalg.eigh(J.T @ (J * w[:, None]))
        seen = ev > UNSEEN_MM2
        step = V[:, seen] @ ((V[:, seen].T @ (J.T @ (w * r))) / (ev[seen] + DAMPING))
        x = step * unscale
        E = _rot(x[:3])
        # real = R (c + E (x - c) + τ) + t
        t = R @ (centre - E @ centre + x[3:]) + t
        R = R @ E
        if np.abs(x[3:]).max() < ICP_STEP and np.abs(x[:3]).max() < ICP_STEP:
            break
    return R, t


class _Basis:
    """The probe points' own axes (their principal directions): the spline's linear part is
    built on the axes they span, so a flat region (all in one plane) is solvable too."""

    def __init__(self, x):
        self.origin = x.mean(axis=0)
        _, s, vt = np.linalg.svd(x - self.origin, full_matrices=False)
        self.axes = vt[s > 1e-3 * max(s[0], 1e-12)]

    def poly(self, x):
        return np.hstack([np.ones((len(x), 1)), (x - self.origin) @ self.axes.T])


def _kernel(a, b):
    r = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(r > 0, r * r * np.log(np.maximum(r, 1e-300)), 0.0)


def _smoothing_spline(x, d, basis):
    """The smoothing thin-plate spline d(x) ≈ K a + P b whose smoothing has the least
    leave-one-out error: (smoothing, a, b, leave-one-out residuals).

    In the null space of Pᵀ (the side conditions Pᵀ a = 0) the spline is a ridge regression:
    with Q2ᵀ K Q2 = U Λ Uᵀ and V = Q2 U, a = V (Λ + λ)⁻¹ Vᵀ d, the residual d - fit is λ a and
    the hat matrix's I - H is λ V (Λ + λ)⁻¹ Vᵀ, so every leave-one-out residual a_i / (I - H)_ii
    of a whole grid of λ comes from one eigen-decomposition."""
    K, P = _kernel(x, x), basis.poly(x)
    k = P.shape[1]
    Q = np.linalg.qr(P, mode="complete")[0]
    Q2 = Q[:, k:]
    lam_k, U = np.linalg.eigh(Q2.T @ K @ Q2)
    lam_k = np.maximum(lam_k, 0.0)
    V = Q2 @ U
    g = V.T @ d
    grid = max(float(np.abs(lam_k).max()), 1e-12) * np.logspace(-10, 1, 45)
    inv = 1.0 / (lam_k[:, None] + grid[None, :])          # (n-k, L)
    a = V @ (g[:, None] * inv)                               # (n, L)
    loo = a / np.maximum((V * V) @ inv, 1e-300)
    best = int(np.argmin(np.mean(loo * loo, axis=0)))
    lam, a, loo = float(grid[best]), a[:, best], loo[:, best]
    b = np.linalg.lstsq(P, d - K @ a - lam * a, rcond=None)[0]
    return lam, a, b, loo


@dataclass
class Registration:
    rotation: np.ndarray          # (3, 3): nominal part frame -> real, x_real = R x + t
    translation: np.ndarray       # (3,)
    centres: np.ndarray           # (m, 3) the spline's centres (touches on the nominal surface)
    normals: np.ndarray           # (m, 3) the nominal normals there
    weights: np.ndarray           # (m,) kernel coefficients
    poly: np.ndarray              # (k,) linear part's coefficients on the basis below
    origin: np.ndarray            # (3,) ...
    axes: np.ndarray              # (k-1, 3)
    spacing: float                # mm: the probes' typical spacing (the fade scales with it)
    stats: dict = field(default_factory=dict)

    # -- the deviation field ----------------------------------------------------------------
    def deviation(self, x: np.ndarray) -> np.ndarray:
        """d(x) (mm, along the nominal normal) at nominal points x, faded out beyond the probes."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        if not len(self.centres):
            return np.zeros(len(x))
        out = np.empty(len(x))
        fade = self._fade(x)
        for lo in range(0, len(x), 20000):   # K is (chunk, m): bounded memory for a big mesh
            xs = x[lo:lo + 20000]
            P = np.hstack([np.ones((len(xs), 1)), (xs - self.origin) @ self.axes.T])
            out[lo:lo + 20000] = _kernel(xs, self.centres) @ self.weights + P @ self.poly
        return out * fade

    def _fade(self, x):
        near, _ = cKDTree(self.centres).query(x)
        lo, hi = FADE[0] * self.spacing, FADE[1] * self.spacing
        return np.clip((hi - near) / max(hi - lo, 1e-9), 0.0, 1.0)

    def rigid(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) @ self.rotation.T + self.translation

    def apply_points(self, points: np.ndarray) -> np.ndarray:
        """Nominal surface points (a boundary loop) onto the real surface. Their normal is taken
        from the nearest touches' (the boundary is snapped onto the sliced surface anyway)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not len(self.centres):
            return self.rigid(p)
        k = min(4, len(self.centres))
        d, idx = cKDTree(self.centres).query(p, k=k)
        d, idx = d.reshape(len(p), k), idx.reshape(len(p), k)
        w = 1.0 / np.maximum(d, 1e-6) ** 2
        n = np.einsum("ij,ijk->ik", w, self.normals[idx])
        n /= np.linalg.norm(n, axis=1, keepdims=True).clip(1e-12)
        return self.rigid(p + self.deviation(p)[:, None] * n)

    def apply_mesh(self, mesh: trimesh.Trimesh) -> trimesh.Trimesh:
        """The real surface: every vertex moved along its normal by the deviation, then by the
        pose. Corners at one position (an STL's triangle soup) move together, so no seam opens."""
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        finite = np.isfinite(v).all(axis=1)
        key = np.where(finite[:, None], np.round(v, 6), np.inf)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        tri = v[f]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])   # area-weighted
        fn[~np.isfinite(fn).all(axis=1)] = 0.0
        corner = inv[f].ravel()
        acc = np.stack([np.bincount(corner, weights=np.repeat(fn[:, k], 3), minlength=inv.max() + 1)
                        for k in range(3)], axis=1)
        n = acc[inv]
        n /= np.linalg.norm(n, axis=1, keepdims=True).clip(1e-300)
        moved = v.copy()
        moved[finite] = self.rigid(v[finite] + self.deviation(v[finite])[:, None] * n[finite])
        return trimesh.Trimesh(moved, f.copy(), process=False)

    # -- the report and storage ----------------------------------------------------------------
    @property
    def rotation_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(self.rotation) - 1) / 2, -1, 1))))

    @property
    def shift_mm(self) -> float:
        """How far the pose moves the probed region's centre."""
        c = self.stats.get("centre", np.zeros(3))
        return float(np.linalg.norm(self.rigid(np.asarray(c)) - np.asarray(c)))

    def report(self) -> dict:
        s = self.stats
        return {"points": int(s.get("points", 0)), "outliers": list(s.get("outliers", [])),
                "rms_mm": round(float(s.get("rms_mm", 0.0)), 4),
                "max_mm": round(float(s.get("max_mm", 0.0)), 4),
                "fit_rms_mm": round(float(s.get("fit_rms_mm", 0.0)), 4),
                "shift_mm": round(self.shift_mm, 4), "rotation_deg": round(self.rotation_deg, 4),
                "deviation_max_mm": round(float(s.get("deviation_max_mm", 0.0)), 4),
                "rigid_rms_mm": round(float(s.get("rigid_rms_mm", 0.0)), 4)}

    def to_json(self) -> dict:
        stats = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in self.stats.items()}
        return {"version": 1, "rotation": self.rotation.tolist(), "translation": self.translation.tolist(),
                "centres": self.centres.tolist(), "normals": self.normals.tolist(),
                "weights": self.weights.tolist(), "poly": self.poly.tolist(), "origin": self.origin.tolist(),
                "axes": self.axes.tolist(), "spacing": self.spacing, "stats": stats}

    @classmethod
    def from_json(cls, d: dict) -> "Registration":
        try:
            arr = lambda key, shape: np.asarray(d[key], dtype=np.float64).reshape(shape)  # noqa: E731
            reg = cls(arr("rotation", (3, 3)), arr("translation", (3,)), arr("centres", (-1, 3)),
                      arr("normals", (-1, 3)), arr("weights", (-1,)), arr("poly", (-1,)),
                      arr("origin", (3,)), arr("axes", (-1, 3)), float(d["spacing"]), dict(d.get("stats", {})))
        except (KeyError, TypeError, ValueError) as exc:
            raise RegistrationError(f"registration: not a stored registration ({type(exc).__name__}: {exc})") from None
        if len(reg.weights) != len(reg.centres) or len(reg.poly) != len(reg.axes) + 1:
            raise RegistrationError("registration: its spline's sizes do not agree")
        return reg


def fit_registration(plan: ProbePlan, measured: np.ndarray, *, tolerance_mm: float = TOLERANCE_MM,
                     max_shift_mm: float = 3.0) -> Registration:
    """The real part from the touches. `measured` (n, 3): where each of the plan's points was
    touched, in the nominal part frame; a NaN row: the probe did not trigger there.

    Refuses (RegistrationError) with too few touches, a probe that did not trigger inside the
    boundary, a part further than `max_shift_mm` from where the job has it, or one whose shape
    is not the job's: more than a few touches further than `tolerance_mm` from the nominal
    surface once the pose is fitted."""
    p = np.asarray(plan.points, np.float64).reshape(-1, 3)
    n = np.asarray(plan.normals, np.float64).reshape(-1, 3)
    m = np.asarray(measured, np.float64).reshape(-1, 3)
    inside = np.asarray(plan.inside, bool).reshape(-1)
    if len(m) != len(p):
        raise RegistrationError(f"measured: {len(m)} points for a plan of {len(p)}")
    missed = ~np.isfinite(m).all(axis=1)
    missed_inside = np.flatnonzero(missed & inside)
    if len(missed_inside):
        k = int(missed_inside[0])
        raise RegistrationError(
            f"the probe did not trigger at point {k} ({_xyz(p[k])}) where the part should be"
            f"{f' (nor at {len(missed_inside) - 1} more)' if len(missed_inside) > 1 else ''}: "
            f"the part is missing, or not the one in the job, or more than a few mm off")
    use = np.flatnonzero(~missed)
    if len(use) < MIN_POINTS:
        raise RegistrationError(f"only {len(use)} probe points touched the part; at least {MIN_POINTS} are needed")
    H = np.zeros((len(p), 3, 3)) if plan.hessians is None else np.asarray(plan.hessians, np.float64)
    pu, nu, mu, Hu = p[use], n[use], m[use], H[use]
    R, t = _rigid(pu, nu, Hu, mu)
    r, foot, _ = _against_surface(R, t, pu, nu, Hu, mu)
    # the shape first: a part that is not the job's can drag the pose far off as well
    max_out = max(1, int(MAX_OUTLIER_SHARE * len(use)))
    far = np.flatnonzero(np.abs(r) > tolerance_mm)
    if len(far) > max_out:
        k = int(far[np.argmax(np.abs(r[far]))])
        raise RegistrationError(
            f"the part is not the one in the job: residual {abs(r[k]):.3f} mm after the rigid fit at "
            f"point {int(use[k])} ({_xyz(pu[k])}), and {len(far) - 1} more beyond {tolerance_mm:g} mm")
    centre = pu.mean(axis=0)
    shift = float(np.linalg.norm(centre @ R.T + t - centre))
    if shift > max_shift_mm:
        raise RegistrationError(f"the part is {shift:.2f} mm from where the job places it (more than "
                                f"{max_shift_mm:g} mm): place it again, or check the job's placement")
    keep = np.ones(len(use), bool)
    keep[far] = False
    outliers = list(far)
    # a point beyond the boundary is predicted from one side only: it may miss by more
    slack_all = np.where(inside[use], 1.0, BEYOND_SLACK)
    for _ in range(2):   # the pose without the outliers; again if the field finds more of them
        R, t = _rigid(pu[keep], nu[keep], Hu[keep], mu[keep])
        r, foot, _ = _against_surface(R, t, pu, nu, Hu, mu)
        basis, found = _Basis(foot[keep]), False
        while True:
            lam, a, b, loo = _smoothing_spline(foot[keep], r[keep], basis)
            limit = max(OUTLIER_MM, OUTLIER_SPREAD * _robust_scale(loo)) * slack_all[keep]
            worst = int(np.argmax(np.abs(loo) / limit))
            if abs(loo[worst]) <= limit[worst] or len(outliers) >= max_out or keep.sum() <= MIN_POINTS:
                break
            idx = int(np.flatnonzero(keep)[worst])
            keep[idx] = False
            outliers.append(idx)
            found = True
        if not found:
            break
    x, r_all = foot, r
    xs = x[keep]
    spacing = float(np.median(cKDTree(xs).query(xs, k=2)[0][:, 1])) if len(xs) > 1 else 1.0
    fitted = r_all[keep] - lam * a
    reg = Registration(R, t, xs, nu[keep], a, b, basis.origin, basis.axes, spacing)
    resid = r_all[keep] - fitted
    # rms_mm, max_mm: each touch against the surface fitted without it (leave-one-out): the
    # fitted surface passes (nearly) through every touch, so its own residuals tell nothing
    reg.stats = {"points": int(len(use)), "outliers": sorted(int(use[i]) for i in outliers),
                 "rms_mm": float(np.sqrt(np.mean(loo ** 2))), "max_mm": float(np.abs(loo).max()),
                 "fit_rms_mm": float(np.sqrt(np.mean(resid ** 2))),
                 "rigid_rms_mm": float(np.sqrt(np.mean(r_all[keep] ** 2))),
                 "deviation_max_mm": float(np.abs(fitted).max()), "smoothing": float(lam),
                 "centre": centre.tolist()}
    return reg


def corrected_inputs(reg: Registration, mesh: trimesh.Trimesh, loops: list[np.ndarray]):
    """The mesh and boundary loops to slice for the real part."""
    return reg.apply_mesh(mesh), [reg.apply_points(l) for l in loops]


def _xyz(p) -> str:
    return "(" + ", ".join(f"{c:.3f}" for c in p) + ")"
