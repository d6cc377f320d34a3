"""Tests of the INRIA 3DGS PLY reader and writer on the real capture and on broken files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import plyfile
import pytest
from numpy.lib.recfunctions import repack_fields

from asbuilt.core.errors import DataError
from asbuilt.core.scene import SH_C0, Splat, read_splat, write_splat
from asbuilt.core.testing import DATA_DIR

DATA = DATA_DIR
FRUIT = DATA / "supersplat_fruit_drops_3dgs" / "fruit_drops_minimal.ply"


def _random_splat(n: int, degree: int, seed: int = 0) -> Splat:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    k = (degree + 1) ** 2
    return Splat(
        means=rng.normal(size=(n, 3)).astype(np.float32),
        quats=q,
        scales=np.exp(rng.normal(-4, 1, size=(n, 3))).astype(np.float32),
        opacities=rng.uniform(0.01, 0.99, size=n).astype(np.float32),
        sh=rng.normal(size=(n, k, 3)).astype(np.float32),
        sh_degree=degree,
    )


def _inria_vertices(splat: Splat, extra: bool = False) -> np.ndarray:
    """Stored (pre-activation) INRIA vertex records built independently of write_splat."""
    n, k = len(splat), (splat.sh_degree + 1) ** 2
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    if extra:
        names.append("transform")
    v = np.zeros(n, dtype=[(c, "f4") for c in names])
    v["x"], v["y"], v["z"] = splat.means.T
    for c in range(3):
        v[f"f_dc_{c}"] = splat.sh[:, 0, c]
        for j in range(k - 1):
            v[f"f_rest_{c * (k - 1) + j}"] = splat.sh[:, 1 + j, c]
        v[f"scale_{c}"] = np.log(splat.scales[:, c])
    v["opacity"] = np.log(splat.opacities / (1 - splat.opacities))
    for c in range(4):
        v[f"rot_{c}"] = splat.quats[:, c] * 3.0
    return v


def _assert_same(a: Splat, b: Splat, atol: float = 1e-5) -> None:
    assert a.sh_degree == b.sh_degree and len(a) == len(b)
    for name in ("means", "quats", "scales", "opacities", "sh"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, rtol=1e-5, err_msg=name)


def test_real_capture_loads_with_degree_3_and_ignores_extra_property():
    s = read_splat(FRUIT)
    assert len(s) == 4721 and s.sh_degree == 3 and s.sh.shape == (4721, 16, 3)
    raw = plyfile.PlyData.read(str(FRUIT))["vertex"]
    np.testing.assert_allclose(s.sh[:, 5, 2], raw["f_rest_34"])  # B channel, coefficient 5 -> 2*15 + 4
    np.testing.assert_allclose(s.opacities, 1 / (1 + np.exp(-raw["opacity"].astype(np.float64))), rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(s.quats, axis=1), 1.0, atol=1e-6)
    assert 0.48 <= s.means[:, 0].min() and s.means[:, 0].max() <= 1.01
    assert 5e-4 < float(np.median(s.scales)) < 1e-2
    np.testing.assert_allclose(s.colours, np.clip(0.5 + SH_C0 * s.sh[:, 0], 0, 1), atol=1e-6)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
@pytest.mark.parametrize("fmt", ["binary_le", "binary_be", "ascii"])
def test_read_every_encoding_and_degree(tmp_path, degree, fmt):
    truth = _random_splat(50, degree, seed=degree)
    v = _inria_vertices(truth, extra=True)
    path = tmp_path / "s.ply"
    byte_order = {"binary_le": "<", "binary_be": ">", "ascii": "="}[fmt]
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")], text=fmt == "ascii",
                    byte_order=byte_order).write(str(path))
    _assert_same(read_splat(path), truth, atol=1e-4 if fmt == "ascii" else 1e-5)


@pytest.mark.parametrize("degree", [0, 3])
def test_write_then_read_round_trip(tmp_path, degree):
    truth = _random_splat(200, degree, seed=7)
    path = tmp_path / "out.ply"
    write_splat(path, truth)
    _assert_same(read_splat(path), truth)
    raw = plyfile.PlyData.read(str(path))["vertex"]
    k = (degree + 1) ** 2
    if degree:
        np.testing.assert_allclose(raw[f"f_rest_{k - 1}"], truth.sh[:, 1, 1])  # first G coefficient
    assert [p.name for p in raw.properties][:3] == ["x", "y", "z"]
    assert not list(tmp_path.glob(".*tmp*"))


def _write(tmp_path: Path, v: np.ndarray) -> Path:
    path = tmp_path / "bad.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(path))
    return path


def test_truncated_file_is_a_data_error(tmp_path):
    path = tmp_path / "t.ply"
    write_splat(path, _random_splat(100, 1))
    data = path.read_bytes()
    path.write_bytes(data[:-37])
    with pytest.raises(DataError, match="truncated"):
        read_splat(path)
    path.write_bytes(data[:40])
    with pytest.raises(DataError, match="end_header"):
        read_splat(path)


def test_missing_property_is_named(tmp_path):
    v = _inria_vertices(_random_splat(10, 0))
    names = [n for n in v.dtype.names if n != "scale_1"]
    with pytest.raises(DataError, match="scale_1"):
        read_splat(_write(tmp_path, repack_fields(v[names])))


def test_nan_and_zero_quaternion_raise_or_are_counted(tmp_path):
    v = _inria_vertices(_random_splat(20, 1))
    v["x"][3] = np.nan
    v["scale_2"][4] = np.inf
    for c in range(4):
        v[f"rot_{c}"][9] = 0.0
    path = _write(tmp_path, v)
    with pytest.raises(DataError, match="2 non finite.*1 zero quaternion.*index 3"):
        read_splat(path)
    s = read_splat(path, on_invalid="drop")
    assert len(s) == 17 and s.dropped == {"non_finite": 2, "zero_quaternion": 1}
    assert np.isfinite(s.means).all()


def test_zero_gaussians_and_bad_rest_count(tmp_path):
    v = _inria_vertices(_random_splat(5, 1))
    with pytest.raises(DataError, match="zero Gaussians"):
        read_splat(_write(tmp_path, v[:0]))
    names = [n for n in v.dtype.names if n != "f_rest_8"]
    with pytest.raises(DataError, match="8 f_rest"):
        read_splat(_write(tmp_path, repack_fields(v[names])))


def test_not_a_ply(tmp_path):
    path = tmp_path / "x.ply"
    path.write_bytes(b"hello world")
    with pytest.raises(DataError, match="not a PLY"):
        read_splat(path)
    with pytest.raises(DataError, match="cannot open"):
        read_splat(tmp_path / "absent.ply")
