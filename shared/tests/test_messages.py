"""Message models: validation at the edges, immutability, JSON form of arrays."""

import numpy as np
import pytest
from pydantic import ValidationError

from asbuilt.core.messages import Camera, GraphEdge, JobEvent, MaskSet, RenderRequest, SceneRef


def test_camera_rejects_bad_values():
    K = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    Camera(width=640, height=480, K=K, world_to_camera=np.eye(4))
    with pytest.raises(ValidationError, match="size"):
        Camera(width=0, height=480, K=K, world_to_camera=np.eye(4))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(ValidationError, match="finite"):
        Camera(width=640, height=480, K=K, world_to_camera=bad)
    skew = np.eye(4)
    skew[0, 1] = 0.5
    with pytest.raises(ValidationError, match="orthonormal"):
        Camera(width=640, height=480, K=K, world_to_camera=skew)


def test_camera_geometry_helpers():
    T = np.eye(4)
    T[:3, 3] = [0, 0, 5]
    cam = Camera(width=64, height=48, K=[[50, 0, 32], [0, 50, 24], [0, 0, 1]], world_to_camera=T)
    np.testing.assert_allclose(cam.position, [0, 0, -5])
    np.testing.assert_allclose(cam.forward, [0, 0, 1])


def test_messages_are_frozen_and_strict():
    ev = JobEvent(job_id="j", seq=1, kind="progress", progress=10)
    with pytest.raises(ValidationError):
        ev.progress = 20
    with pytest.raises(ValidationError):
        JobEvent(job_id="j", seq=1, kind="progress", surprise=1)
    with pytest.raises(ValidationError):
        GraphEdge(source=1, target=2, relation="touches")


def test_array_json_form_round_trips():
    ms = MaskSet.from_dense(np.ones((1, 4, 4), bool), [0.8])
    again = MaskSet.model_validate_json(ms.model_dump_json())
    np.testing.assert_array_equal(again.dense(), ms.dense())


def test_mask_scores_validated():
    with pytest.raises(ValueError):
        MaskSet.from_dense(np.ones((1, 2, 2), bool), [1.5])


def test_render_request_json_schema_available():
    schema = RenderRequest.model_json_schema()
    assert "camera" in schema["properties"]
    SceneRef(scan_id="s", splat_path="/x.ply")
