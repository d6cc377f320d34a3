"""Set-of-marks overlay: numbered masks drawn on the rendered RGB with OpenCV, and PNG encoding."""

from __future__ import annotations

import cv2
import numpy as np

_PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [220, 190, 255],
     [170, 110, 40], [255, 250, 200], [128, 0, 0], [170, 255, 195], [128, 128, 0], [255, 215, 180]],
    np.uint8,
)


def colour(i: int) -> tuple[int, int, int]:
    """RGB colour of mark i."""
    c = _PALETTE[i % len(_PALETTE)]
    return int(c[0]), int(c[1]), int(c[2])


def label_anchor(mask: np.ndarray) -> tuple[int, int]:
    """(x, y) pixel deepest inside a (H, W) bool mask: where its number is drawn."""
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return int(x), int(y)


def draw_marks(rgb: np.ndarray, masks: np.ndarray, ids: list[int], *, alpha: float = 0.4,
               captions: dict[int, str] | None = None) -> np.ndarray:
    """Overlay (H, W, 3) uint8 RGB with M masks (M, H, W) bool: tinted fill, contour and the number ids[i].

    `captions` optionally maps an id to text written after its number (e.g. the label)."""
    out = rgb.astype(np.float32).copy()
    for i, m in enumerate(masks):
        out[m] = (1 - alpha) * out[m] + alpha * np.array(colour(ids[i]), np.float32)
    out = np.clip(out, 0, 255).astype(np.uint8)
    h = rgb.shape[0]
    scale = max(0.3, h / 600.0)
    thick = max(1, int(round(h / 400)))
    for i, m in enumerate(masks):
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, colour(ids[i]), thick)
    for i, m in enumerate(masks):
        if not m.any():
            continue
        x, y = label_anchor(m)
        text = str(ids[i]) + (f" {captions[ids[i]]}" if captions and ids[i] in captions else "")
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        x0 = int(np.clip(x - tw // 2, 0, max(0, out.shape[1] - tw)))
        y0 = int(np.clip(y + th // 2, th, out.shape[0] - 1))
        cv2.rectangle(out, (x0 - 1, y0 - th - 1), (x0 + tw + 1, y0 + base), (0, 0, 0), -1)
        cv2.putText(out, text, (x0, y0), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA)
    return out


def png_bytes(rgb: np.ndarray) -> bytes:
    """Encode (H, W, 3) uint8 RGB as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def read_png(path) -> np.ndarray:
    """Read a PNG as (H, W, 3) uint8 RGB."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(path)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def mask_bbox(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) pixel box of a (H, W) mask, x1/y1 exclusive."""
    ys, xs = np.nonzero(mask)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1
