"""End to end: a small synthetic site through the whole stack (real processes, zenoh, HTTP gateway) with a
segment job kept small by settings; the job succeeds and its results agree with the input and each other."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]

SMALL_JOB_ENV = {
    "ASBUILT_ORCHESTRATOR_IMAGE_WIDTH": "80",
    "ASBUILT_ORCHESTRATOR_IMAGE_HEIGHT": "60",
    "ASBUILT_ORCHESTRATOR_LOOKS_AROUND": "3",
    "ASBUILT_ORCHESTRATOR_LOOKS_UP": "0",
    "ASBUILT_ORCHESTRATOR_MAX_STATIONS": "1",
    "ASBUILT_ORCHESTRATOR_MAX_VIEWS": "4",
    "ASBUILT_RENDERER_THREADS": "1",
}


def test_segment_job_end_to_end_through_the_gateway(tmp_path):
    from asbuilt.cli.commands.segment import run_job
    from asbuilt.core.net import free_port
    from asbuilt.cli.stack import Stack
    from asbuilt.core.scene import read_cloud
    from asbuilt.core.scene.writers import read_labelled_ply
    from asbuilt.orchestrator.evaluate import evaluate, load_gt, load_results
    from asbuilt.synth import generate_site, write_site

    site = tmp_path / "site"
    write_site(generate_site(3, "small"), site)
    out = tmp_path / "results"
    with Stack(vlm_workers=1, gateway_port=free_port(), router_port=free_port(), data_dir=tmp_path / "data",
               env=SMALL_JOB_ENV, on_event=lambda _m: None) as stack:
        args = argparse.Namespace(splat=site / "splat.ply", cloud=site / "cloud.ply", anchors=site / "anchors.json",
                                  vocabulary=None, token=None, out=out, timeout=200.0)
        assert run_job(stack.gateway_url, args) == 0

    for name in ("labelled.ply", "segments.json", "scene_graph.json", "trace.json", "alignment.json", "report.html"):
        assert (out / name).is_file(), name
    xyz, inst, lab, names = read_labelled_ply(out / "labelled.ply")
    np.testing.assert_array_equal(xyz, read_cloud(site / "cloud.ply").xyz)
    seg = json.loads((out / "segments.json").read_text())
    assert names == seg["labels"]
    assert seg["instances"], "the job found no instance at all"
    for e in seg["instances"]:
        sel = inst == e["id"]
        assert int(sel.sum()) == e["points"]
        assert (lab[sel] == seg["labels"].index(e["label"])).all()
        lo, hi = np.asarray(e["aabb"]["min"]), np.asarray(e["aabb"]["max"])
        assert (xyz[sel] >= lo - 1e-9).all() and (xyz[sel] <= hi + 1e-9).all()
    trace = json.loads((out / "trace.json").read_text())
    steps = {s["step"] for s in trace["steps"]}
    assert {"align", "plan", "view", "masks", "prompt", "answer", "merge", "stop"} <= steps
    assert trace["views"] <= 4
    align = json.loads((out / "alignment.json").read_text())
    gt = json.loads((site / "gt.json").read_text())
    assert align["scale"] == pytest.approx(gt["splat_to_cloud"]["scale"], rel=0.02)
    pred = load_results(out)
    report = evaluate(load_gt(site / "gt.json", n_points=len(pred["instance"])), pred)
    assert report["categories"]["wall"]["tp"] + report["categories"]["floor"]["tp"] + report["categories"]["ceiling"]["tp"] >= 1
