"""The sam backend's real loading and mask generation code on a tiny randomly initialised SAM model."""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from functools import partial

import numpy as np
import pytest

torch = pytest.importorskip("torch")
if importlib.util.find_spec("segment_anything") is None:
    pytest.skip("segment-anything (the segmenter's 'sam' extra) is not installed", allow_module_level=True)

from asbuilt.core.errors import BackendUnavailable, ConfigError  # noqa: E402
from asbuilt.segmenter.registry import create_backend  # noqa: E402
from asbuilt.segmenter.settings import SegmenterSettings  # noqa: E402
from asbuilt.segmenter.testing import Box, render, room  # noqa: E402
from asbuilt.segmenter.views import View  # noqa: E402

TINY = "vit_tiny_test"
OTHER = "vit_tiny_other"


def _torchvision_usable() -> bool:
    try:
        importlib.import_module("torchvision.ops.boxes")
        return True
    except (ImportError, RuntimeError):
        return False


def _nms(boxes, scores, iou_threshold):
    order = torch.argsort(scores, descending=True)
    keep = []
    while order.numel():
        i = order[0]
        keep.append(int(i))
        if order.numel() == 1:
            break
        rest = order[1:]
        lt = torch.maximum(boxes[i, :2], boxes[rest, :2])
        rb = torch.minimum(boxes[i, 2:], boxes[rest, 2:])
        inter = (rb - lt).clamp(min=0).prod(1)
        iou = inter / (_box_area(boxes[i : i + 1]) + _box_area(boxes[rest]) - inter)
        order = rest[iou <= iou_threshold]
    return torch.tensor(keep, dtype=torch.long)


def _box_area(boxes):
    return (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])


def _batched_nms(boxes, scores, idxs, iou_threshold):
    if boxes.numel() == 0:
        return torch.empty(0, dtype=torch.long)
    offsets = idxs.to(boxes) * (boxes.max() + 1)
    return _nms(boxes + offsets[:, None], scores, iou_threshold)


def _resize(image, size):
    import cv2

    h, w = size
    return cv2.resize(np.asarray(image), (w, h), interpolation=cv2.INTER_LINEAR)


@pytest.fixture
def segment_anything(monkeypatch: pytest.MonkeyPatch):
    """segment_anything, importable. FAKE torchvision stand-in when the real one cannot load here: PyPI's
    torchvision is built for CUDA torch and does not import beside this CPU-only torch, so this test puts
    in its place the four functions segment-anything calls (greedy NMS, box area, resize, to_pil_image)."""
    if not _torchvision_usable():
        tv = types.ModuleType("torchvision")
        ops = types.ModuleType("torchvision.ops")
        boxes = types.ModuleType("torchvision.ops.boxes")
        boxes.batched_nms, boxes.box_area = _batched_nms, _box_area
        transforms = types.ModuleType("torchvision.transforms")
        functional = types.ModuleType("torchvision.transforms.functional")
        functional.resize, functional.to_pil_image = _resize, np.asarray
        tv.ops, ops.boxes, tv.transforms, transforms.functional = ops, boxes, transforms, functional
        for name, mod in {
            "torchvision": tv,
            "torchvision.ops": ops,
            "torchvision.ops.boxes": boxes,
            "torchvision.transforms": transforms,
            "torchvision.transforms.functional": functional,
        }.items():
            monkeypatch.setitem(sys.modules, name, mod)
        for name in [m for m in sys.modules if m.startswith("segment_anything") or m == "asbuilt.segmenter.backends.sam"]:
            monkeypatch.delitem(sys.modules, name)
    sa = importlib.import_module("segment_anything")
    monkeypatch.setitem(sa.sam_model_registry, TINY, _build_tiny)
    monkeypatch.setitem(sa.sam_model_registry, OTHER, partial(_build_tiny, dim=48))
    yield sa
    for name in [m for m in sys.modules if m.startswith("segment_anything") or m == "asbuilt.segmenter.backends.sam"]:
        monkeypatch.delitem(sys.modules, name, raising=False)


def _build_tiny(checkpoint=None, dim=32):
    """A SAM with a 64 px, 1-block, `dim`-wide ViT encoder and a small decoder (random weights)."""
    from segment_anything.modeling import ImageEncoderViT, MaskDecoder, PromptEncoder, Sam, TwoWayTransformer

    size, patch = 64, 16
    torch.manual_seed(0)
    return Sam(
        image_encoder=ImageEncoderViT(
            img_size=size, patch_size=patch, embed_dim=dim, depth=1, num_heads=2, mlp_ratio=2.0, out_chans=dim,
            qkv_bias=True, norm_layer=partial(torch.nn.LayerNorm, eps=1e-6), use_rel_pos=True, window_size=2,
            global_attn_indexes=(0,),
        ),
        prompt_encoder=PromptEncoder(
            embed_dim=dim, image_embedding_size=(size // patch, size // patch), input_image_size=(size, size),
            mask_in_chans=8,
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(depth=1, embedding_dim=dim, mlp_dim=64, num_heads=2),
            transformer_dim=dim, iou_head_depth=2, iou_head_hidden_dim=32,
        ),
        pixel_mean=[123.675, 116.28, 103.53],
        pixel_std=[58.395, 57.12, 57.375],
    )


@pytest.fixture
def tiny_checkpoint(tmp_path, segment_anything):
    path = tmp_path / "tiny_sam.pth"
    torch.save(_build_tiny().state_dict(), path)
    return path


def _settings(**kw) -> SegmenterSettings:
    base = dict(backend="sam", sam_model_type=TINY, sam_points_per_side=4, sam_pred_iou_thresh=0.0,
                sam_stability_score_thresh=0.0)
    return SegmenterSettings(**{**base, **kw})


def test_tiny_sam_checkpoint_loads_and_generates_well_formed_masks(tiny_checkpoint):
    v = render(room() + [Box((0.3, 0.6, 3.0), (0.4, 0.4, 0.4))], 96, 72)
    invalid = np.zeros(v.depth_m.shape, bool)
    invalid[:, :10] = True
    backend = create_backend(_settings(sam_checkpoint=str(tiny_checkpoint)))
    assert backend.name == "sam"
    trained = _build_tiny().state_dict()
    for key, value in backend.model.state_dict().items():
        assert torch.equal(value, trained[key]), key
    out = backend.segment(View(v.rgb, v.depth_m, None, ~invalid, v.K))
    assert out.masks.dtype == bool and out.masks.ndim == 3 and out.masks.shape[1:] == (72, 96)
    assert out.masks.shape[0] >= 1 and out.scores.shape == (out.masks.shape[0],)
    assert out.scores.dtype == np.float32 and ((out.scores >= 0) & (out.scores <= 1)).all()
    assert np.all(np.diff(out.scores) <= 0)
    assert not out.masks[:, invalid].any()
    assert out.masks.reshape(out.masks.shape[0], -1).any(1).all()


def test_missing_checkpoint_names_the_setting():
    with pytest.raises(BackendUnavailable, match="ASBUILT_SEGMENTER_SAM_CHECKPOINT"):
        create_backend(SegmenterSettings(backend="sam"))


def test_absent_checkpoint_file_names_the_setting_and_path(tmp_path, segment_anything):
    missing = tmp_path / "nope.pth"
    with pytest.raises(BackendUnavailable, match="ASBUILT_SEGMENTER_SAM_CHECKPOINT.*nope.pth"):
        create_backend(_settings(sam_checkpoint=str(missing)))


def test_checkpoint_of_another_architecture_is_a_config_error(tiny_checkpoint, segment_anything):
    with pytest.raises(ConfigError, match="does not fit ASBUILT_SEGMENTER_SAM_MODEL_TYPE"):
        create_backend(_settings(sam_checkpoint=str(tiny_checkpoint), sam_model_type=OTHER))


def test_garbage_checkpoint_is_refused(tmp_path, segment_anything):
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(BackendUnavailable, match="not a readable torch checkpoint"):
        create_backend(_settings(sam_checkpoint=str(bad)))
