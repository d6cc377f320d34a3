"""Active perception loop vs a single-pass baseline (initial looks only, no operations) on synthetic sites:
per-category recall, dangling ends left, views rendered and wall time per stage."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

MODES = {"active": {}, "single_pass": {"max_operations": 0}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `asbuilt bench agent`."""
    parser.add_argument("--seeds", default="11,12", help="comma-separated synthetic site seeds (default 11,12)")
    parser.add_argument("--size", choices=["small", "medium"], default="small")
    parser.add_argument("--out", type=Path, default=Path("bench-agent"), help="working folder (default ./bench-agent)")
    parser.add_argument("--max-views", type=int, default=None, help="view cap per job (default: the orchestrator's)")
    parser.add_argument("--timeout", type=float, default=3600.0, help="per-job limit in seconds")
    parser.add_argument("--modes", default=",".join(MODES),
                        help=f"comma-separated modes to run per site (default {','.join(MODES)})")


def _run_job(client, scan_id: str, inputs: dict, out: Path, timeout_s: float) -> tuple[dict, float]:
    from asbuilt.cli.commands.segment import _problem
    from asbuilt.core.errors import AsbuiltError

    t0 = time.perf_counter()
    r = client.post("/v1/processes/segment/execution", json={"inputs": {"scan": scan_id, **inputs}})
    if r.status_code != 201:
        raise AsbuiltError(f"job refused: {_problem(r)}")
    job_id = r.json()["jobID"]
    last = -1.0
    while True:
        st = client.get(f"/v1/jobs/{job_id}").json()
        if st["progress"] != last:
            sys.stderr.write(f"  {job_id[:12]} {st['progress']:5.1f}% {st.get('message', '')[:70]}\n")
            last = st["progress"]
        if st["status"] in ("successful", "failed", "dismissed"):
            break
        if time.perf_counter() - t0 > timeout_s:
            raise AsbuiltError(f"job {job_id} not done after {timeout_s:g} s")
        time.sleep(1.0)
    wall = time.perf_counter() - t0
    if st["status"] != "successful":
        raise AsbuiltError(f"job {job_id} ended {st['status']}: {st.get('message', '')}")
    out.mkdir(parents=True, exist_ok=True)
    for item in client.get(f"/v1/jobs/{job_id}/results").json()["results"]:
        if item["name"] in ("labelled.ply", "segments.json", "scene_graph.json", "trace.json"):
            (out / item["name"]).write_bytes(client.get(item["href"]).content)
    return st, wall


def run(args: argparse.Namespace) -> int:
    """Generate the sites, start the stack, run both modes per site, print and write bench.json."""
    import contextlib

    import httpx

    from asbuilt.cli.commands.segment import _problem
    from asbuilt.core.net import free_port
    from asbuilt.cli.stack import Stack
    from asbuilt.core.errors import AsbuiltError
    from asbuilt.orchestrator.evaluate import COUNTED, evaluate, load_gt, load_results
    from asbuilt.orchestrator.state import atomic_write_json
    from asbuilt.synth import generate_site, write_site

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = sorted(set(modes) - set(MODES))
    if unknown or not modes:
        raise AsbuiltError(f"--modes takes {', '.join(MODES)}; got {args.modes!r}")
    out = args.out.resolve()
    extra = {"max_views": args.max_views} if args.max_views else {}
    rows = []
    with Stack(vlm_workers=1, gateway_port=free_port(), router_port=free_port(), data_dir=out / ".asbuilt") as stack:
        with httpx.Client(base_url=stack.gateway_url, timeout=httpx.Timeout(30, write=600)) as client:
            for seed in seeds:
                site = out / f"site-{seed}"
                write_site(generate_site(seed, args.size), site)
                with contextlib.ExitStack() as files:
                    parts = {n: (f"{n}", files.enter_context((site / f).open("rb")), "application/octet-stream")
                             for n, f in (("splat", "splat.ply"), ("cloud", "cloud.ply"), ("anchors", "anchors.json"))}
                    r = client.post("/v1/scans", files=parts)
                if r.status_code != 201:
                    raise AsbuiltError(f"upload refused: {_problem(r)}")
                scan_id = r.json()["id"]
                for mode in modes:
                    inputs = MODES[mode]
                    sys.stderr.write(f"site {seed}, {mode}\n")
                    res_dir = out / f"site-{seed}" / mode
                    _, wall = _run_job(client, scan_id, {**inputs, **extra}, res_dir, args.timeout)
                    pred = load_results(res_dir)
                    rep = evaluate(load_gt(site / "gt.json", n_points=len(pred["instance"])), pred)
                    trace = json.loads((res_dir / "trace.json").read_text())
                    stop = trace.get("stop", {})
                    rows.append({"seed": seed, "mode": mode, "wall_s": wall, "views": trace.get("views"),
                                 "rounds": trace.get("rounds"), "dangling_left": stop.get("dangling"),
                                 "coverage": stop.get("coverage"), "stages_s": trace.get("timings_s", {}),
                                 "recall": {c: rep["categories"][c]["recall"] for c in COUNTED},
                                 "precision": {c: rep["categories"][c]["precision"] for c in COUNTED},
                                 "counts": {c: {k: rep["categories"][c][k] for k in ("tp", "fp", "fn")} for c in COUNTED},
                                 "total": rep["total"], "topology": rep["topology"]["accuracy"]})
    atomic_write_json(out / "bench.json", {"sites": seeds, "size": args.size, "rows": rows})
    _print(rows, COUNTED)
    return 0


def _f(x) -> str:
    return "  -  " if x is None else f"{x:5.2f}"


def _print(rows: list[dict], counted: list[str]) -> None:
    head = f"{'seed':>5} {'mode':<12}{'P':>6}{'R':>6}{'topo':>6}{'dangl':>6}{'views':>6}{'wall s':>8}  stages (s)"
    print(head)
    for r in rows:
        stages = " ".join(f"{k}={v:.1f}" for k, v in sorted(r["stages_s"].items()))
        print(f"{r['seed']:>5} {r['mode']:<12}{_f(r['total']['precision']):>6}{_f(r['total']['recall']):>6}"
              f"{_f(r['topology']):>6}{r['dangling_left'] if r['dangling_left'] is not None else '-':>6}"
              f"{r['views']:>6}{r['wall_s']:>8.1f}  {stages}")
    print("per-category TP/FP/FN summed over the sites:")
    print(f"{'mode':<12}" + "".join(f"{c[:9]:>10}" for c in counted) + f"{'total':>11}")
    for mode in dict.fromkeys(r["mode"] for r in rows):
        mine = [r for r in rows if r["mode"] == mode]
        cells, tot = [], [0, 0, 0]
        for c in counted:
            tp, fp, fn = (sum(r["counts"][c][k] for r in mine) for k in ("tp", "fp", "fn"))
            tot = [tot[0] + tp, tot[1] + fp, tot[2] + fn]
            cells.append(f"{tp}/{fp}/{fn}")
        p = tot[0] / (tot[0] + tot[1]) if tot[0] + tot[1] else None
        rc = tot[0] / (tot[0] + tot[2]) if tot[0] + tot[2] else None
        print(f"{mode:<12}" + "".join(f"{x:>10}" for x in cells) + f"  P {_f(p)} R {_f(rc)}")
    print("per-category recall:")
    print(f"{'seed':>5} {'mode':<12}" + "".join(f"{c[:6]:>7}" for c in counted))
    for r in rows:
        print(f"{r['seed']:>5} {r['mode']:<12}" + "".join(f"{_f(r['recall'][c]):>7}" for c in counted))
