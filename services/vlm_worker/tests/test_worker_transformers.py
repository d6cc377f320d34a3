"""The `transformers` backend on a tiny randomly initialised LLaVA-style model that the test builds and saves.

The weights are random, so the reply is garbage: the test checks that the real path runs (lazy load of
a local directory through AutoProcessor / AutoModelForImageTextToText, chat template, image inputs,
generation) and that garbage becomes a clear ModelOutputError, never an answer.
"""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt.core.errors import ConfigError, ModelOutputError
from asbuilt.core.messages.vlm import LabelMasksTask, ParseInstructionTask
from asbuilt.vlm_worker.settings import VlmWorkerSettings

transformers = pytest.importorskip("transformers")
pytest.importorskip("PIL")

TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n{% if m['content'] is string %}{{ m['content'] }}{% else %}"
    "{% for c in m['content'] %}{% if c['type'] == 'image' %}<image>{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}{% endfor %}"
    "{% endif %}<|im_end|>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)


def make_tiny_model(path) -> None:
    """A byte-level tokenizer, a 28 px CLIP-style vision tower and a 1-layer Llama, saved as a model directory."""
    import torch
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import (
        CLIPImageProcessorPil, CLIPVisionConfig, LlamaConfig, LlavaConfig, LlavaForConditionalGeneration,
        LlavaProcessor, PreTrainedTokenizerFast,
    )

    specials = ["<pad>", "<|im_start|>", "<|im_end|>", "<image>"]
    tok = Tokenizer(models.BPE(vocab={ch: i for i, ch in enumerate(sorted(pre_tokenizers.ByteLevel.alphabet()))}, merges=[]))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.add_special_tokens(specials)
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<pad>")
    ids = {s: tokenizer.convert_tokens_to_ids(s) for s in specials}
    processor = LlavaProcessor(
        image_processor=CLIPImageProcessorPil(size={"shortest_edge": 28}, crop_size={"height": 28, "width": 28}),
        tokenizer=tokenizer, chat_template=TEMPLATE, patch_size=14, vision_feature_select_strategy="default",
        num_additional_image_tokens=1, image_token="<image>",
    )
    config = LlavaConfig(
        vision_config=CLIPVisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=28, patch_size=14, projection_dim=32),
        text_config=LlamaConfig(
            vocab_size=len(tokenizer), hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
            num_key_value_heads=1, max_position_embeddings=8192, eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<pad>"], bos_token_id=ids["<pad>"],
        ),
        image_token_id=ids["<image>"], vision_feature_select_strategy="default", vision_feature_layer=-1,
    )
    torch.manual_seed(0)
    LlavaForConditionalGeneration(config).save_pretrained(path)
    processor.save_pretrained(path)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny_llava")
    make_tiny_model(path)
    return path


def test_local_model_loads_lazily_generates_and_rejects_garbage(model_dir):
    from asbuilt.vlm_worker.transformers_backend import TransformersBackend

    backend = TransformersBackend(VlmWorkerSettings(backend="transformers", transformers_model_dir=str(model_dir), max_new_tokens=12))
    assert backend._net is None and backend.model == f"transformers:{model_dir.name}"
    with pytest.raises(ModelOutputError) as err:
        backend.answer(ParseInstructionTask(text="Open the valve next to the pump"))
    assert backend._net is not None and backend.last_output
    assert err.value.detail["output"] == backend.last_output[:500]
    image = np.random.default_rng(0).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    with pytest.raises(ModelOutputError):
        backend.answer(LabelMasksTask(image=image, mask_ids=[1, 2], vocabulary=["door"]))
    assert backend.last_output
    backend.close()


def test_missing_model_directory_is_a_config_error(tmp_path):
    from asbuilt.vlm_worker.transformers_backend import TransformersBackend

    with pytest.raises(ConfigError, match="ASBUILT_VLM_TRANSFORMERS_MODEL_DIR"):
        TransformersBackend(VlmWorkerSettings(backend="transformers"))
    with pytest.raises(ConfigError, match="no config.json"):
        TransformersBackend(VlmWorkerSettings(backend="transformers", transformers_model_dir=str(tmp_path)))
