"""Brute-force reference renderer: per Gaussian, per pixel, in float64 numpy; slow and obviously correct.

No tiles, no boxes, no batching: every pixel looks at every projected Gaussian in depth order and composites
with the classic 3DGS rules (see torch_cpu). Used by the tests to check the fast backends."""

from __future__ import annotations

import numpy as np

from asbuilt.core.messages import Camera

from .gaussians import Frame

ALPHA_MAX = 0.999
_C0 = 0.28209479177387814
_C1 = 0.4886025119029199
_C2 = [1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396]
_C3 = [-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
       -0.4570457994644658, 1.445305721320277, -0.5900435899266435]


def sh_colour(sh: np.ndarray, d: np.ndarray, degree: int) -> np.ndarray:
    """Colour (3,) of one Gaussian: SH coefficients sh (K, 3), unit view direction d (3,)."""
    x, y, z = d
    c = _C0 * sh[0]
    if degree >= 1:
        c = c - _C1 * y * sh[1] + _C1 * z * sh[2] - _C1 * x * sh[3]
    if degree >= 2:
        c = (c + _C2[0] * x * y * sh[4] + _C2[1] * y * z * sh[5] + _C2[2] * (2 * z * z - x * x - y * y) * sh[6]
             + _C2[3] * x * z * sh[7] + _C2[4] * (x * x - y * y) * sh[8])
    if degree >= 3:
        c = (c + _C3[0] * y * (3 * x * x - y * y) * sh[9] + _C3[1] * x * y * z * sh[10]
             + _C3[2] * y * (4 * z * z - x * x - y * y) * sh[11]
             + _C3[3] * z * (2 * z * z - 3 * x * x - 3 * y * y) * sh[12]
             + _C3[4] * x * (4 * z * z - x * x - y * y) * sh[13] + _C3[5] * z * (x * x - y * y) * sh[14]
             + _C3[6] * x * (x * x - 3 * y * y) * sh[15])
    return np.maximum(c + 0.5, 0.0)


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def render_reference(
    means: np.ndarray,
    quats: np.ndarray,
    scales: np.ndarray,
    opacities: np.ndarray,
    sh: np.ndarray,
    sh_degree: int,
    camera: Camera,
    attributes: np.ndarray | None = None,
) -> Frame:
    """Render N Gaussians (means (N, 3), quats (N, 4) wxyz, scales (N, 3), opacities (N,), sh (N, K, 3),
    optional attributes (N, C)) into `camera` one pixel at a time."""
    K = camera.K_array
    Tw = camera.world_to_camera_array
    R, t = Tw[:3, :3], Tw[:3, 3]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    W, H = camera.width, camera.height
    campos = camera.position
    rows = []
    for i in range(means.shape[0]):
        p = R @ means[i].astype(np.float64) + t
        if p[2] <= 0.01 or opacities[i] <= 1.0 / 255.0:
            continue
        Rq = _rotation(quats[i].astype(np.float64))
        S = np.diag(scales[i].astype(np.float64))
        cov_world = Rq @ S @ S @ Rq.T
        cov_cam = R @ cov_world @ R.T
        # The projection Jacobian is evaluated at a point clamped to 1.3x the view frustum, as in 3DGS.
        tx = np.clip(p[0] / p[2], -(cx / fx + 0.15 * W / fx), (W - cx) / fx + 0.15 * W / fx) * p[2]
        ty = np.clip(p[1] / p[2], -(cy / fy + 0.15 * H / fy), (H - cy) / fy + 0.15 * H / fy) * p[2]
        J = np.array([[fx / p[2], 0.0, -fx * tx / p[2] ** 2], [0.0, fy / p[2], -fy * ty / p[2] ** 2]])
        cov2 = J @ cov_cam @ J.T + 0.3 * np.eye(2)
        if np.linalg.det(cov2) <= 0:
            continue
        conic = np.linalg.inv(cov2)
        u = fx * p[0] / p[2] + cx
        v = fy * p[1] / p[2] + cy
        d = means[i].astype(np.float64) - campos
        colour = sh_colour(sh[i].astype(np.float64), d / np.linalg.norm(d), sh_degree)
        rows.append((p[2], i, u, v, conic, float(opacities[i]), colour))
    rows.sort(key=lambda r: (r[0], r[1]))
    C = 0 if attributes is None else attributes.shape[1]
    rgb = np.zeros((H, W, 3))
    depth = np.zeros((H, W))
    alpha_img = np.zeros((H, W))
    attr_img = np.zeros((H, W, C))
    best = np.full((H, W), -1, dtype=np.int32)
    if rows:
        z = np.array([r[0] for r in rows])
        ids = np.array([r[1] for r in rows])
        uv = np.array([[r[2], r[3]] for r in rows])
        con = np.array([r[4] for r in rows])
        op = np.array([r[5] for r in rows])
        col = np.array([r[6] for r in rows])
        att = None if attributes is None else attributes[ids].astype(np.float64)
    bg = np.asarray(camera.background, dtype=np.float64)
    for py in range(H):
        for px in range(W):
            T = 1.0
            c = np.zeros(3)
            dsum = 0.0
            a_sum = np.zeros(C)
            best_w = 0.0
            if rows:
                dx = px + 0.5 - uv[:, 0]
                dy = py + 0.5 - uv[:, 1]
                sigma = 0.5 * (con[:, 0, 0] * dx * dx + con[:, 1, 1] * dy * dy) + con[:, 0, 1] * dx * dy
                alpha = np.minimum(ALPHA_MAX, op * np.exp(-sigma))
                for j in np.nonzero((alpha >= 1.0 / 255.0) & (sigma >= 0))[0]:
                    t_next = T * (1.0 - alpha[j])
                    if t_next < 1e-4:
                        break
                    w = alpha[j] * T
                    c += w * col[j]
                    dsum += w * z[j]
                    if att is not None:
                        a_sum += w * att[j]
                    if w > best_w:
                        best_w = w
                        best[py, px] = ids[j]
                    T = t_next
            a = 1.0 - T
            rgb[py, px] = c + T * bg
            alpha_img[py, px] = a
            depth[py, px] = dsum / a if a > 0 else 0.0
            attr_img[py, px] = a_sum
    return Frame(
        rgb=rgb.astype(np.float32),
        depth_m=depth.astype(np.float32),
        alpha=alpha_img.astype(np.float32),
        attributes=None if attributes is None else attr_img.astype(np.float32),
        max_weight_id=best,
    )

