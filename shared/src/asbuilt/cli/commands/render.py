"""`asbuilt render`: render a splat from the cameras in cameras.json to NNN_rgb.png, NNN_depth.npy, NNN_alpha.npy."""

from __future__ import annotations

import argparse
import io
import json
import os
import tempfile
from pathlib import Path

from asbuilt.core.errors import DataError, InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `asbuilt render`."""
    parser.add_argument("--splat", required=True, help="3DGS PLY (INRIA layout)")
    parser.add_argument("--cameras", required=True,
                        help='JSON list of {"width", "height", "K" (3x3), "world_to_camera" (4x4, OpenCV axes), '
                             'optional "background" (RGB 0..1)}')
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--backend", default="auto", choices=["auto", "torch_cpu", "gsplat"],
                        help="auto picks gsplat where CUDA and gsplat are present, else torch_cpu")


def read_cameras(path: str | os.PathLike) -> list:
    """The cameras of a cameras.json file as `Camera` models; DataError naming the file, entry and problem."""
    from pydantic import ValidationError

    from asbuilt.core.messages import Camera

    p = Path(path)
    try:
        raw = json.loads(p.read_text())
    except FileNotFoundError:
        raise DataError(p, "file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(p, f"not readable JSON ({exc})") from exc
    if not isinstance(raw, list) or not raw:
        raise DataError(p, "must be a non-empty JSON list of camera objects")
    cams = []
    for i, item in enumerate(raw):
        if not isinstance(item, dict):
            raise DataError(p, f"camera {i} is not a JSON object")
        missing = [k for k in ("width", "height", "K", "world_to_camera") if k not in item]
        if missing:
            raise DataError(p, f"camera {i} lacks {', '.join(missing)}")
        try:
            cams.append(Camera.model_validate(item))
        except ValidationError as exc:
            detail = "; ".join(
                (".".join(str(x) for x in e["loc"]) + ": " if e["loc"] else "") + e["msg"] for e in exc.errors()
            )
            raise DataError(p, f"camera {i} is invalid: {detail}") from None
    return cams


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def run(args: argparse.Namespace) -> int:
    """Render every camera in list order and write its three files."""
    import cv2
    import numpy as np

    from asbuilt.core.scene import read_splat
    from asbuilt.renderer.backend import create_backend

    cams = read_cameras(args.cameras)
    if not Path(args.splat).is_file():
        raise DataError(args.splat, "splat file not found")
    splat = read_splat(args.splat)
    if len(splat) == 0:
        raise InputError(f"{args.splat} holds no Gaussians")
    backend = create_backend(args.backend)
    scene = backend.prepare(splat)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i, cam in enumerate(cams):
        frame = backend.render(scene, cam, want_ids=False)
        ok, png = cv2.imencode(".png", cv2.cvtColor(frame.rgb_uint8(), cv2.COLOR_RGB2BGR))
        if not ok:
            raise InputError(f"camera {i}: PNG encoding failed")
        _write_atomic(out / f"{i:03d}_rgb.png", png.tobytes())
        for name, arr in (("depth", frame.depth_m), ("alpha", frame.alpha)):
            buf = io.BytesIO()
            np.save(buf, arr.astype(np.float32))
            _write_atomic(out / f"{i:03d}_{name}.npy", buf.getvalue())
        print(f"{i:03d}: {cam.width}x{cam.height} coverage {float((frame.alpha > 0.5).mean()):.1%} ({backend.name})")
    return 0
