"""Segmenter quality: mean best-match IoU per category on rendered views of synthetic sites."""

from __future__ import annotations

import argparse
import time


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `asbuilt bench segment`."""
    parser.add_argument("--seeds", default="0,1,2", help="comma-separated synthetic site seeds (default 0,1,2)")
    parser.add_argument("--views", type=int, default=4, help="views per site: headings around each scanner")
    parser.add_argument("--width", type=int, default=320, help="view width in pixels (default 320)")
    parser.add_argument("--height", type=int, default=240, help="view height in pixels (default 240)")
    parser.add_argument("--hfov", type=float, default=70.0, help="horizontal field of view in degrees")
    parser.add_argument("--backend", default="classical", help="segmenter backend (settings from ASBUILT_SEGMENTER_*)")
    parser.add_argument("--normals", choices=["depth", "rendered"], default="rendered",
                        help="normals rendered from Gaussian orientations (default, as the loop sends them) or "
                             "derived from depth + intrinsics")
    parser.add_argument("--up-views", type=int, default=2,
                        help="extra views per site tilted 55 degrees up, so ceiling fixtures are seen (default 2)")
    parser.add_argument("--min-gt-px", type=int, default=400, help="smallest GT object counted, pixels")
    parser.add_argument("--small-gt-px", type=int, default=100,
                        help="a second table counts GT objects down to this many pixels (lights, vents, pipes)")
    parser.add_argument("--granularity", choices=["objects", "parts"], default="objects",
                        help="masks per object (default) or the parts the perception loop asks for")
    parser.add_argument("--threads", type=int, default=2, help="torch threads for rendering")


def _cameras(site, n_views: int, width: int, height: int, hfov_deg: float, up_views: int = 0):
    """Cameras in the splat frame: at each scanner, `n_views` spread headings pitched 15 degrees down,
    then `up_views` headings pitched 55 degrees up (towards lights, vents, sprinklers and pipes)."""
    import numpy as np

    from asbuilt.core.messages import Camera

    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    K = [[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]]
    m = np.asarray(site.splat_to_cloud, dtype=np.float64)
    scale = float(np.cbrt(np.linalg.det(m[:3, :3])))
    rot, trans = m[:3, :3] / scale, m[:3, 3]
    scanners = [np.asarray(s, float) for s in site.gt["scanners"]]
    out = []
    looks = [(k, 20.0 + 360.0 * k / n_views + 45.0 * (k % len(scanners)), -15.0) for k in range(n_views)]
    looks += [(k, 65.0 + 360.0 * k / max(1, up_views) + 45.0 * (k % len(scanners)), 55.0) for k in range(up_views)]
    for k, yaw_deg, pitch_deg in looks:
        centre = scanners[k % len(scanners)]
        yaw = np.radians(yaw_deg)
        pitch = np.radians(pitch_deg)
        fwd = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        r_cam = np.stack([right, down, fwd])
        t = np.eye(4)
        t[:3, :3] = r_cam @ rot
        t[:3, 3] = (r_cam @ trans - r_cam @ centre) / scale
        out.append(Camera(width=width, height=height, K=K, world_to_camera=t.tolist()))
    return out


def run(args: argparse.Namespace) -> int:
    """Render, segment and score every view; print a table per category and the overall mean."""
    import numpy as np
    import torch

    from asbuilt.core.messages.masks import SegmentRequest
    from asbuilt.renderer.torch_cpu import TorchCpuBackend, quat_to_rotmat
    from asbuilt.segmenter.evaluate import QualityReport, best_match_ious, mask_best_ious
    from asbuilt.segmenter.registry import create_backend
    from asbuilt.segmenter.settings import SegmenterSettings
    from asbuilt.segmenter.service import SegmenterService
    from asbuilt.synth import generate_site

    torch.set_num_threads(max(1, args.threads))
    settings = SegmenterSettings(backend=args.backend)
    service = SegmenterService(create_backend(settings), min_score=0.0, max_masks=settings.max_masks)
    renderer = TorchCpuBackend()
    report = QualityReport()
    small = QualityReport()
    seg_ms: list[float] = []
    scores: list[float] = []
    mask_ious: list[float] = []
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    print(f"segmenter bench: backend={args.backend}, {len(seeds)} sites x {args.views} views, "
          f"{args.width}x{args.height} (+{args.up_views} looking up), normals from {args.normals}, "
          f"granularity {args.granularity}")
    for seed in seeds:
        site = generate_site(seed)
        category_of = {int(i["id"]): str(i["category"]) for i in site.gt["instances"]}
        scene = renderer.prepare(site.splat)
        axes = None
        if args.normals == "rendered":
            rotm = quat_to_rotmat(torch.from_numpy(np.asarray(site.splat.quats, np.float32))).numpy()
            axes = rotm[np.arange(len(rotm)), :, np.argmin(np.asarray(site.splat.scales), axis=1)]
        for k, cam in enumerate(_cameras(site, args.views, args.width, args.height, args.hfov, args.up_views)):
            attrs = None
            if axes is not None:
                w2c = cam.world_to_camera_array
                n_cam = axes @ w2c[:3, :3].T
                p_cam = np.asarray(site.splat.means, np.float64) @ w2c[:3, :3].T + w2c[:3, 3]
                n_cam *= -np.sign((n_cam * p_cam).sum(1, keepdims=True) + 1e-12)
                attrs = n_cam.astype(np.float32)
            frame = renderer.render(scene, cam, attributes=attrs, want_ids=True)
            valid = (frame.alpha > 0.5) & (frame.depth_m > 0)
            depth = np.where(valid, frame.depth_m, 0.0).astype(np.float32)
            ids = frame.max_weight_id
            gt = np.where(valid & (ids >= 0), site.splat_instance[np.maximum(ids, 0)], -1)
            normals = None
            if attrs is not None:
                normals = np.where(valid[..., None], frame.attributes, np.nan).astype(np.float32)
            req = SegmentRequest(rgb=frame.rgb_uint8(), depth_m=depth, normals=normals, camera=cam,
                                 granularity=args.granularity)
            t0 = time.perf_counter()
            masks = service.segment(req)
            seg_ms.append(1000.0 * (time.perf_counter() - t0))
            dense = masks.dense()
            scores.extend(float(s) for s in masks.scores)
            mask_ious.extend(float(x) for x in mask_best_ious(dense, gt))
            ious = best_match_ious(dense, gt, min_gt_px=args.min_gt_px)
            report.add(ious, category_of)
            small.add(best_match_ious(dense, gt, min_gt_px=args.small_gt_px), category_of)
            mean = float(np.mean(list(ious.values()))) if ious else float("nan")
            print(f"  site {seed} view {k}: {len(masks)} masks, {len(ious)} GT objects, "
                  f"mean best IoU {mean:.3f}, {seg_ms[-1]:.0f} ms")
    print(f"GT objects of at least {args.min_gt_px} px:")
    print(report.table())
    print(f"GT objects of at least {args.small_gt_px} px (small fixtures included):")
    print(small.table())
    if seg_ms:
        print(f"segment time per view: median {np.median(seg_ms):.0f} ms, max {max(seg_ms):.0f} ms")
    if scores:
        sc, mi = np.asarray(scores), np.asarray(mask_ious)
        for name, sel in (("score >= 0.7", sc >= 0.7), ("score <  0.7", sc < 0.7)):
            iou = f"{mi[sel].mean():.3f}" if sel.any() else "-"
            print(f"masks with {name}: {int(sel.sum()):>4}, mean IoU with their best GT object {iou}")
    return 0
