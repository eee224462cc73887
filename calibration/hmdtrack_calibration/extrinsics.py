# SPDX-License-Identifier: Apache-2.0
"""Where the headset cameras sit on the head: T_head_cam of each, with its uncertainty.

Two methods (docs/calibration.md):

- **board**: a ChArUco board is seen at once by the capture rig (whose cameras are calibrated) and by
  the headset cameras, over many board and head poses. Each instant gives the board's pose in the
  rig (multi-view PnP over the rig cameras) and, through each headset camera's own PnP and the
  tracked head pose, one estimate of that camera's T_head_cam. A robust mean of those (outlying
  instants rejected) starts a bundle adjustment of every headset camera's T_head_cam together with
  every board pose, over all corners of all cameras; corners that stand out are rejected and the
  adjustment repeated. σ comes from the inverse of JᵀJ scaled by the residual variance.
- **landmarks** (the paper's method): 2D–3D correspondences between headset image points and
  tracked-mesh vertices on one or a few frames → PnP with RANSAC → T_head_cam, refined on the inliers.

Poses are perturbed on the left (T = [exp(ω) R0 | t0 + δt]), so the σ of ω is a rotation
uncertainty about the axes of the pose's reference frame (the head frame for T_head_cam).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from .boards import MIN_CORNERS, Detection
from .errors import CalibrationError
from .geometry import CameraModel, exp_so3, from_rvec_tvec, inv, make_T, robust_mean_pose, rotation_angle_deg
from .session import Session

REJECT_SIGMAS = 5.0        # corners further than this many robust σ of their camera's residuals are outliers
MIN_REJECT_PX = 0.5        # ... but never closer than this
MIN_VIEWS = 3              # instants per headset camera for the board method


@dataclass
class CameraExtrinsics:
    role: str
    model: CameraModel
    T_head_cam: np.ndarray
    covariance: np.ndarray                         # 6x6 of (ω [rad], δt [m])
    residuals: dict
    views_used: list[int]
    views_rejected: dict[int, str]                 # instant -> why
    per_view_rms: dict[int, float] = field(default_factory=dict)

    @property
    def sigma_rotation_deg(self) -> np.ndarray:
        return np.degrees(np.sqrt(np.diag(self.covariance)[:3]))

    @property
    def sigma_translation_mm(self) -> np.ndarray:
        return 1e3 * np.sqrt(np.diag(self.covariance)[3:])


@dataclass
class Observation:
    """The corners one camera saw at one instant, and how well the solution explains them."""
    camera: str
    instant: int
    ids: np.ndarray
    pixels: np.ndarray
    residual: np.ndarray | None = None   # [N, 2] px, observed − predicted
    inlier: np.ndarray | None = None     # bool [N]


@dataclass
class ExtrinsicsResult:
    method: str
    cameras: dict[str, CameraExtrinsics]
    rig_residuals: dict = field(default_factory=dict)
    board_poses: dict[int, np.ndarray] = field(default_factory=dict)   # instant -> T_rig_board
    instants_rejected: dict[int, str] = field(default_factory=dict)
    observations: list[Observation] = field(default_factory=list)


def _perturb(T0: np.ndarray, xi: np.ndarray) -> np.ndarray:
    return make_T(exp_so3(xi[:3]) @ T0[:3, :3], T0[:3, 3] + xi[3:])


def _project(model: CameraModel, T_cam_board: np.ndarray, points: np.ndarray) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(T_cam_board[:3, :3])
    px, _ = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, T_cam_board[:3, 3], model.K, model.dist)
    return px.reshape(-1, 2)


def _pnp(model: CameraModel, points: np.ndarray, pixels: np.ndarray) -> np.ndarray | None:
    """T_cam_board from a planar board's corners (IPPE, then Levenberg-Marquardt); None if it fails."""
    ok, rvec, tvec = cv2.solvePnP(points, pixels, model.K, model.dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(points, pixels, model.K, model.dist, rvec, tvec)
    T = from_rvec_tvec(rvec, tvec)
    return T if T[2, 3] > 0 else None


def _stats(res: np.ndarray) -> dict:
    if len(res) == 0:
        return {"rms": None, "median": None, "p95": None, "max": None, "observations": 0}
    norm = np.linalg.norm(res, axis=1)
    return {"rms": float(np.sqrt(np.mean(norm ** 2))), "median": float(np.median(norm)),
            "p95": float(np.percentile(norm, 95)), "max": float(norm.max()), "observations": len(norm)}


def _board_pose_in_rig(session: Session, k: int, points: np.ndarray) -> np.ndarray | None:
    """The board's pose in the rig at instant k, from every rig camera that saw it."""
    seen = [(name, d) for name in session.rig if len(d := session.detections.get((name, k), _EMPTY)) >= MIN_CORNERS]
    if not seen:
        return None
    name, d = max(seen, key=lambda s: len(s[1]))
    cam = session.rig[name]
    T_cam_board = _pnp(cam.model, points[d.ids], d.pixels)
    if T_cam_board is None:
        return None
    T0 = cam.T_rig_cam @ T_cam_board

    def residual(xi):
        T = _perturb(T0, xi)
        return np.concatenate([(_project(session.rig[n].model, inv(session.rig[n].T_rig_cam) @ T, points[o.ids])
                                - o.pixels).ravel() for n, o in seen])

    return _perturb(T0, least_squares(residual, np.zeros(6), method="lm").x)


_EMPTY = Detection(np.zeros(0, int), np.zeros((0, 2)))


def calibrate_board(session: Session, roles: list[str] | None = None) -> ExtrinsicsResult:
    """The board method; `roles` picks headset cameras (all of the session's by default)."""
    roles = roles or list(session.headset)
    points = session.board.corners
    K = len(session.instants)
    result = ExtrinsicsResult("board", {})
    board0 = {}
    for k in range(K):
        T = _board_pose_in_rig(session, k, points)
        if T is None:
            result.instants_rejected[k] = "no rig camera saw the board"
        else:
            board0[k] = T
    if not board0:
        raise CalibrationError(f"{session.recording}: no rig camera saw the board at any of {K} instants")
    init, used, rejected = {}, {}, {}
    for role in roles:
        model = session.headset[role]
        estimates, ks, why = [], [], {}
        for k in range(K):
            d = session.detections.get((role, k), _EMPTY)
            if len(d) < MIN_CORNERS:
                if len(d):  # some corners, too few to trust (no corners at all: the board was elsewhere)
                    why[k] = f"{len(d)} corners (fewer than {MIN_CORNERS})"
                continue
            if k not in board0:
                why[k] = "the rig did not see the board"
                continue
            T_cam_board = _pnp(model, points[d.ids], d.pixels)
            if T_cam_board is None:
                why[k] = "PnP failed"
                continue
            estimates.append(inv(session.T_rig_head[k]) @ board0[k] @ inv(T_cam_board))
            ks.append(k)
        if len(ks) < MIN_VIEWS:
            raise CalibrationError(
                f"{session.recording}: headset camera {role} saw the board at {len(ks)} usable instants "
                f"(need at least {MIN_VIEWS})" + ("" if ks else ": it never sees the board"))
        Ts = np.array(estimates)
        mean, keep = robust_mean_pose(Ts)
        for k, T, ok in zip(ks, Ts, keep):
            if not ok:
                why[k] = (f"its pose disagrees with the others by {rotation_angle_deg(T[:3, :3], mean[:3, :3]):.2f}° / "
                          f"{1e3 * np.linalg.norm(T[:3, 3] - mean[:3, 3]):.2f} mm")
        init[role], used[role], rejected[role] = mean, [k for k, ok in zip(ks, keep) if ok], why
    _bundle_adjust(session, result, roles, init, used, rejected, board0, points)
    return result


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]× for each row of v [N, 3] → [N, 3, 3]."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], 1)


def _left_jacobian(w: np.ndarray) -> np.ndarray:
    """J_l(ω) of SO(3): d(exp(ω) u)/dω = −[exp(ω) u]× J_l(ω)."""
    theta = np.linalg.norm(w)
    W = _skew(w[None])[0]
    if theta < 1e-8:
        return np.eye(3) + 0.5 * W
    return (np.eye(3) + (1 - np.cos(theta)) / theta ** 2 * W + (theta - np.sin(theta)) / theta ** 3 * W @ W)


def _pixels_and_jacobian(model: CameraModel, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera-frame points and d(pixel)/d(point) [N, 2, 3] (OpenCV's d/dtvec at tvec = 0)."""
    px, J = cv2.projectPoints(p_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), model.K, model.dist)
    return px.reshape(-1, 2), J[:, 3:6].reshape(-1, 2, 3)


def levenberg_marquardt(residual, jacobian, x0: np.ndarray, *, huber: float | None = None,
                        iterations: int = 100, tol: float = 1e-10) -> np.ndarray:
    """Minimizes Σ ρ(r_i(x)) by Levenberg-Marquardt on the normal equations (JᵀWJ is small: 6 per pose),
    ρ the square or, with `huber`, Huber's function at that scale (by reweighting: W = ρ'(r)/r)."""
    def weights(r):
        if huber is None:
            return np.ones_like(r)
        a = np.abs(r)
        return np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-300))

    def cost(r):
        if huber is None:
            return 0.5 * float(r @ r)
        a = np.abs(r)
        return float(np.sum(np.where(a <= huber, 0.5 * r * r, huber * a - 0.5 * huber * huber)))

    x = np.array(x0, float)
    r = residual(x)
    c = cost(r)
    lam = 1e-3
    for _ in range(iterations):
        J = jacobian(x)
        w = weights(r)
        JtW = J.T.multiply(w) if hasattr(J, "multiply") else J.T * w
        A = JtW @ J
        A = A.toarray() if hasattr(A, "toarray") else np.asarray(A)
        g = np.asarray(JtW @ r).ravel()
        diag = np.maximum(np.diag(A), 1e-12)
        while True:
            try:
                dx = -np.linalg.solve(A + lam * np.diag(diag), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            r_new = residual(x + dx)
            c_new = cost(r_new)
            if c_new <= c:
                break
            lam *= 4
            if lam > 1e12:
                return x
        x, r, done = x + dx, r_new, c - c_new <= tol * max(c, 1e-30) and np.abs(dx).max() < 1e-12 + tol
        c = c_new
        lam = max(lam / 3, 1e-9)
        if done or np.abs(dx).max() < 1e-13:
            break
    return x


def _bundle_adjust(session, result, roles, init, used, rejected, board0, points):
    """Every headset camera's T_head_cam and every board pose T_rig_board(k), over the corners of all
    cameras (rig cameras fixed, intrinsics fixed), with an analytic Jacobian."""
    frames = sorted(board0)
    col = {("cam", r): 6 * i for i, r in enumerate(roles)}
    col.update({("board", k): 6 * (len(roles) + j) for j, k in enumerate(frames)})
    n_params = 6 * (len(roles) + len(frames))
    obs: list[Observation] = []
    for k in frames:
        for name in session.rig:
            d = session.detections.get((name, k), _EMPTY)
            if len(d) >= MIN_CORNERS:
                obs.append(Observation(name, k, d.ids, d.pixels, inlier=np.ones(len(d), bool)))
        for role in roles:
            if k in used[role]:
                d = session.detections[(role, k)]
                obs.append(Observation(role, k, d.ids, d.pixels, inlier=np.ones(len(d), bool)))
    T_head_rig = {k: inv(session.T_rig_head[k]) for k in frames}
    T_cam_rig = {n: inv(c.T_rig_cam) for n, c in session.rig.items()}

    def evaluate(x, o: Observation, jacobian: bool):
        """Predicted pixels of o's corners, and d(pixels)/d(board ξ), d(pixels)/d(camera ξ)."""
        cb = col[("board", o.instant)]
        wb, db = x[cb:cb + 3], x[cb + 3:cb + 6]
        T0 = board0[o.instant]
        Rb = exp_so3(wb) @ T0[:3, :3]
        q = points[o.ids] @ Rb.T                       # exp(ω) R0 X
        p_rig = q + T0[:3, 3] + db
        if o.camera in session.rig:
            A = T_cam_rig[o.camera]
            model, d_rig = session.rig[o.camera].model, A[:3, :3]
            p_cam = p_rig @ A[:3, :3].T + A[:3, 3]
        else:
            cc = col[("cam", o.camera)]
            wc, dc = x[cc:cc + 3], x[cc + 3:cc + 6]
            Tc0 = init[o.camera]
            R_hc = exp_so3(wc) @ Tc0[:3, :3]
            t_hc = Tc0[:3, 3] + dc
            H = T_head_rig[o.instant]
            v = p_rig @ H[:3, :3].T + H[:3, 3] - t_hc   # head-frame point minus the camera centre
            p_cam = v @ R_hc
            model, d_rig = session.headset[o.camera], R_hc.T @ H[:3, :3]
        if not jacobian:
            return _project(model, np.eye(4), p_cam), None, None
        px, J_pt = _pixels_and_jacobian(model, p_cam)
        # p_rig = exp(ω) R0 X + t0 + δ: d/dω = −[q]× J_l(ω), d/dδ = I.
        d_board = np.concatenate([-_skew(q) @ _left_jacobian(wb), np.broadcast_to(np.eye(3), (len(q), 3, 3))], 2)
        J_board = J_pt @ d_rig @ d_board
        J_cam = None
        if o.camera not in session.rig:
            # p_cam = R0ᵀ exp(−ω) v: d/dω = R0ᵀ [exp(−ω) v]× J_l(−ω); d/dδ = −R_hcᵀ.
            u = v @ exp_so3(-wc).T
            d_w = Tc0[:3, :3].T @ _skew(u) @ _left_jacobian(-wc)
            d_cam = np.concatenate([d_w, np.broadcast_to(-R_hc.T, (len(q), 3, 3))], 2)
            J_cam = J_pt @ d_cam
        return px, J_board, J_cam

    def active():
        return [o for o in obs if o.inlier.any()]

    def residual(x):
        return np.concatenate([(evaluate(x, o, False)[0][o.inlier] - o.pixels[o.inlier]).ravel() for o in active()])

    def jacobian(x):
        rows, cols, vals, row = [], [], [], 0
        for o in active():
            _, Jb, Jc = evaluate(x, o, True)
            for J, c in ((Jb, col[("board", o.instant)]), (Jc, col.get(("cam", o.camera)))):
                if J is None:
                    continue
                J = J[o.inlier].reshape(-1, 6)             # rows: u0, v0, u1, v1, ...
                r = row + np.repeat(np.arange(len(J)), 6)
                rows.append(r)
                cols.append(np.tile(np.arange(c, c + 6), len(J)))
                vals.append(J.ravel())
            row += 2 * int(o.inlier.sum())
        return coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(row, n_params)).tocsr()

    def solve(x0, huber):
        return levenberg_marquardt(residual, jacobian, x0, huber=huber)

    def predict(x, o):
        return evaluate(x, o, False)[0]

    x = solve(np.zeros(n_params), huber=1.0)
    # Corners the robust fit cannot explain are outliers (a misdetected corner, a motion-blurred view):
    # per camera, beyond REJECT_SIGMAS robust standard deviations.
    for name in [*session.rig, *roles]:
        mine = [o for o in obs if o.camera == name]
        if not mine:
            continue
        norms = [np.linalg.norm(o.pixels - predict(x, o), axis=1) for o in mine]
        sigma = 1.4826 * np.median(np.concatenate(norms))
        limit = max(REJECT_SIGMAS * sigma, MIN_REJECT_PX)
        for o, nrm in zip(mine, norms):
            o.inlier = nrm <= limit
    x = solve(x, huber=None)
    J = jacobian(x)
    m, n = J.shape
    s2 = float(np.sum(residual(x) ** 2)) / max(m - n, 1)
    cov = np.linalg.pinv((J.T @ J).toarray()) * s2
    for o in obs:
        o.residual = o.pixels - predict(x, o)
    result.observations = obs
    result.board_poses = {k: _perturb(board0[k], x[col[("board", k)]:][:6]) for k in frames}
    rig_res = [o.residual[o.inlier] for o in obs if o.camera in session.rig]
    result.rig_residuals = {**_stats(np.concatenate(rig_res) if rig_res else np.zeros((0, 2))),
                            "rejected": int(sum((~o.inlier).sum() for o in obs if o.camera in session.rig))}
    for role in roles:
        c = col[("cam", role)]
        mine = [o for o in obs if o.camera == role]
        res = np.concatenate([o.residual[o.inlier] for o in mine])
        stats = {**_stats(res), "rejected": int(sum((~o.inlier).sum() for o in mine))}
        per_view = {o.instant: float(np.sqrt(np.mean(np.sum(o.residual[o.inlier] ** 2, axis=1)))) for o in mine
                    if o.inlier.any()}
        result.cameras[role] = CameraExtrinsics(role, session.headset[role], _perturb(init[role], x[c:c + 6]),
                                                cov[c:c + 6, c:c + 6], stats, used[role], rejected[role], per_view)


# ---- landmarks --------------------------------------------------------------------------------------

LANDMARK_HEADER = ["#timestamp [ns]", "camera", "u", "v", "x", "y", "z"]


@dataclass
class Landmark:
    timestamp: int
    camera: str
    pixel: np.ndarray   # (2,)
    point: np.ndarray   # (3,) tracked-mesh vertex in the rig frame, metres


def read_landmarks(path: str | Path) -> list[Landmark]:
    """`#timestamp [ns],camera,u,v,x,y,z`: a headset image point (pixels) and the tracked-mesh vertex it
    shows, in the rig frame at that instant (metres)."""
    path = Path(path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path}: cannot read the landmarks ({e})") from None
    if not rows or [c.strip() for c in rows[0]] != LANDMARK_HEADER:
        raise CalibrationError(f"{path}:1: expected the header '{','.join(LANDMARK_HEADER)}'")
    out = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != 7:
            raise CalibrationError(f"{path}:{n}: expected 7 fields, got {len(row)}")
        try:
            t = int(row[0])
            values = np.array([float(v) for v in row[2:]])
        except ValueError:
            raise CalibrationError(f"{path}:{n}: expected an integer timestamp, a camera role and 5 numbers") from None
        if not np.all(np.isfinite(values)):
            raise CalibrationError(f"{path}:{n}: numbers must be finite")
        out.append(Landmark(t, row[1].strip(), values[:2], values[2:]))
    if not out:
        raise CalibrationError(f"{path}: no landmarks")
    return out


def calibrate_landmarks(session: Session, landmarks: list[Landmark], ransac_px: float = 3.0) -> ExtrinsicsResult:
    """PnP with RANSAC per headset camera on landmarks of one or more instants (head-frame points via
    the tracked head pose of each landmark's instant), refined on the inliers with its covariance."""
    result = ExtrinsicsResult("landmarks", {})
    tol = int(np.median(np.diff(session.instants))) // 2 if len(session.instants) > 1 else 1
    by_role: dict[str, list[tuple[int, Landmark]]] = {}
    for lm in landmarks:
        if lm.camera not in session.headset:
            raise CalibrationError(f"landmarks: camera {lm.camera!r} is not a headset camera of {session.recording} "
                                   f"({', '.join(session.headset)})")
        k = int(np.argmin(np.abs(session.instants - lm.timestamp)))
        if abs(int(session.instants[k]) - lm.timestamp) > tol:
            raise CalibrationError(f"landmarks: no tracked head pose within {tol} ns of timestamp {lm.timestamp}")
        by_role.setdefault(lm.camera, []).append((k, lm))
    for role, items in by_role.items():
        model = session.headset[role]
        X = np.array([(inv(session.T_rig_head[k]) @ np.append(lm.point, 1.0))[:3] for k, lm in items])
        u = np.array([lm.pixel for _, lm in items])
        if len(items) < MIN_CORNERS:
            raise CalibrationError(f"landmarks: camera {role} has {len(items)} correspondences (need {MIN_CORNERS})")
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(X, u, model.K, model.dist, reprojectionError=ransac_px,
                                                     iterationsCount=2000, confidence=0.9999,
                                                     flags=cv2.SOLVEPNP_SQPNP)
        if not ok or inliers is None or len(inliers) < MIN_CORNERS:
            raise CalibrationError(f"landmarks: PnP with RANSAC found no consistent pose for camera {role}")
        inl = np.zeros(len(items), bool)
        inl[inliers.ravel()] = True
        T0 = inv(from_rvec_tvec(rvec, tvec))  # T_head_cam

        def residual(xi, sel, T0=T0, model=model, X=X, u=u):
            T_cam_head = inv(_perturb(T0, xi))
            return (_project(model, T_cam_head, X[sel]) - u[sel]).ravel()

        sol = least_squares(residual, np.zeros(6), args=(inl,), method="lm")
        T = _perturb(T0, sol.x)
        res = u - _project(model, inv(T), X)
        inl = np.linalg.norm(res, axis=1) <= ransac_px
        sol = least_squares(residual, sol.x, args=(inl,), method="lm")
        T = _perturb(T0, sol.x)
        res = u - _project(model, inv(T), X)
        J = sol.jac
        s2 = 2 * sol.cost / max(J.shape[0] - 6, 1)
        cov = np.linalg.pinv(J.T @ J) * s2
        ks = sorted({k for k, _ in items})
        stats = {**_stats(res[inl]), "rejected": int((~inl).sum())}
        result.cameras[role] = CameraExtrinsics(role, model, T, cov, stats, ks, {})
        result.observations.append(Observation(role, ks[0], np.arange(len(items)), u, res, inl))
    return result


def propagate(session: Session, result: ExtrinsicsResult) -> dict[str, np.ndarray]:
    """Each headset camera's pose in the rig at every instant: T_rig_cam(t) = T_rig_head(t) · T_head_cam."""
    return {role: session.T_rig_head @ cam.T_head_cam for role, cam in result.cameras.items()}


def check_calibration(session: Session, T_head_cam: dict[str, np.ndarray]) -> ExtrinsicsResult:
    """A headset calibration tried on a (board) session: the board's pose from the rig at each instant,
    and how far each headset camera's corners lie from where T_head_cam puts them."""
    points = session.board.corners
    result = ExtrinsicsResult("check", {})
    for k in range(len(session.instants)):
        T_rig_board = _board_pose_in_rig(session, k, points)
        if T_rig_board is None:
            result.instants_rejected[k] = "no rig camera saw the board"
            continue
        result.board_poses[k] = T_rig_board
        for name, cam in session.rig.items():
            d = session.detections.get((name, k), _EMPTY)
            if len(d) >= MIN_CORNERS:
                px = _project(cam.model, inv(cam.T_rig_cam) @ T_rig_board, points[d.ids])
                result.observations.append(Observation(name, k, d.ids, d.pixels, d.pixels - px,
                                                       np.ones(len(d), bool)))
        for role, T in T_head_cam.items():
            d = session.detections.get((role, k), _EMPTY)
            if len(d) >= MIN_CORNERS:
                px = _project(session.headset[role], inv(T) @ inv(session.T_rig_head[k]) @ T_rig_board, points[d.ids])
                result.observations.append(Observation(role, k, d.ids, d.pixels, d.pixels - px, np.ones(len(d), bool)))
    return result
