"""Deployment files: compose names every service with a command, router pinned and without multicast, k8s complete."""

import re
from pathlib import Path

import yaml

from asbuilt.core.keys import SERVICES

ROOT = Path(__file__).resolve().parents[1]


def _json5_loose(text: str) -> str:
    return re.sub(r"//.*", "", text)


def test_compose_names_every_service_with_a_command():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    for name in SERVICES:
        assert name in services, f"docker-compose.yml lacks {name}"
        assert services[name]["command"][:3] == ["python", "-m", f"asbuilt.{name}"]
        assert services[name]["environment"]["ASBUILT_ZENOH_CONNECT"] == "tcp/zenoh:7447"
    assert services["vlm_worker"]["deploy"]["replicas"] >= 1
    image = services["zenoh"]["image"]
    assert re.fullmatch(r"eclipse/zenoh:\d+\.\d+\.\d+", image), image
    assert (ROOT / "Dockerfile").is_file()


def test_router_config_is_explicit_without_multicast():
    text = _json5_loose((ROOT / "deploy/zenoh/router.json5").read_text())
    assert re.search(r"multicast:\s*\{\s*enabled:\s*false", text)
    assert "tcp/0.0.0.0:7447" in text


def test_gpu_override_and_k8s_manifests():
    gpu = yaml.safe_load((ROOT / "deploy/compose.gpu.yml").read_text())["services"]
    assert any("vllm" in name for name in gpu)
    assert gpu["vlm_worker"]["environment"]["ASBUILT_VLM_BACKEND"] == "openai"
    docs = [d for f in (ROOT / "deploy/k8s").glob("*.yaml") for d in yaml.safe_load_all(f.read_text()) if d]
    deployments = {d["metadata"]["name"]: d for d in docs if d["kind"] == "Deployment"}
    for name in SERVICES:
        dep = deployments[name.replace("_", "-")]
        assert dep["spec"]["template"]["spec"]["containers"][0]["command"] == ["python", "-m", f"asbuilt.{name}"]
    assert "zenoh" in deployments
