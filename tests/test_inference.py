"""Prediction copies of the dynamics network: the fused and bfloat16 fast paths, their probes and fallbacks."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from distirl import hardware
from distirl.planning import dynamics as D
from distirl.planning import inference as I
from distirl.planning.dynamics import DynamicsConfig, DynamicsModel


def _small_model(seed=0, ensemble=1, predict_dtype="float32"):
    """A 3-d linear system's model, hidden 16 (layer sizes 5, 16, 16, 3)."""
    rng = np.random.default_rng(seed)
    s, a = rng.uniform(-1, 1, (300, 3)).astype(np.float32), rng.uniform(-1, 1, (300, 2)).astype(np.float32)
    s2 = (0.9 * s + a @ np.array([[0.5, 0.0, 0.2], [0.0, -0.3, 0.1]])).astype(np.float32)
    cfg = DynamicsConfig(hidden=16, epochs=2, ensemble=ensemble, predict_dtype=predict_dtype)
    m = DynamicsModel(state_dim=3, action_dim=2, config=cfg, seed=seed)
    m.train(s, a, s2)
    return m


DTYPE_TOL = {torch.float32: 1e-5, torch.bfloat16: 0.05}


@pytest.mark.parametrize("ensemble", [1, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16], ids=["float32", "bf16"])
@pytest.mark.parametrize("fused", [True, False], ids=["fused", "fallback"])
def test_inference_copy_matches_the_training_module(monkeypatch, ensemble, dtype, fused):
    m = _small_model(4, ensemble=ensemble)
    sizes = (5, 16, 16, 3)
    if fused and not I.fused_linear_works(dtype, sizes):
        pytest.skip(f"oneDNN's fused linear in {I.DTYPE_TAGS[dtype]} fails its probe on this CPU: "
                    "only the fallback is checked here")
    if not fused:
        monkeypatch.setattr(I, "fused_linear_works", lambda dt, sz: False)
    x = torch.randn(200, 5)
    with torch.no_grad():
        want = m.net(x.unsqueeze(0).expand(ensemble, -1, -1))
        inf = I.InferenceMLP(m.net, dtype)
        assert inf.fused is fused and inf.dtype == dtype
        assert inf.path == f"{'fused' if fused else 'module'}-{I.DTYPE_TAGS[dtype]}"
        for rows in (200, 3):                       # the fused kernels and the small-batch module path
            got = inf(x[:rows]).float()
            assert got.shape == (ensemble, rows, 3)
            np.testing.assert_allclose(got.numpy(), want[:, :rows].numpy(),
                                       atol=DTYPE_TOL[dtype] * float(want.abs().max()))


def _raises(*args, **kwargs):
    raise RuntimeError("could not create a primitive descriptor for the inner product forward propagation primitive")


@pytest.mark.parametrize("kernel", [_raises, lambda x, w, b, relu: x @ w.T + b],
                         ids=["raises", "wrong-values"])   # the AVX2 bfloat16 failure; a kernel that skips the ReLU
def test_fused_probe_refuses_a_failing_kernel(monkeypatch, caplog, kernel):
    monkeypatch.setattr(I, "fused_linear", kernel)
    monkeypatch.setattr(I, "_warned", set())
    sizes = (5, 16, 16, 3)
    assert not I.fused_linear_works.__wrapped__(torch.float32, sizes)
    monkeypatch.setattr(I, "fused_linear_works", I.fused_linear_works.__wrapped__)
    m = _small_model(4)
    x = torch.randn(100, 5)
    with torch.no_grad(), caplog.at_level("WARNING", logger=I.__name__):
        inf = I.InferenceMLP(m.net, torch.float32)
        I.InferenceMLP(m.net, torch.float32)
        assert inf.path == "module-float32"
        np.testing.assert_allclose(inf(x)[0].numpy(), m.net(x[None])[0].numpy(), atol=1e-6)
    assert sum("fused linear" in r.message for r in caplog.records) == 1     # one log line, not one per copy


def test_a_failing_bfloat16_module_falls_back_to_float32(monkeypatch):
    monkeypatch.setattr(D, "native_bfloat16", lambda: True)
    monkeypatch.setattr(I, "module_works", lambda dt, sz: False)
    m32, m16 = _small_model(2), _small_model(2, predict_dtype="bfloat16")
    m16.set_weights(m32.get_weights(), version=1)
    assert m16.predict_path.endswith("-float32") and m16.predict_path == m32.predict_path
    rng = np.random.default_rng(11)
    s, a = rng.uniform(-1, 1, (200, 3)).astype(np.float32), rng.uniform(-1, 1, (200, 2)).astype(np.float32)
    np.testing.assert_array_equal(m16.predict(s, a), m32.predict(s, a))


def test_probes_agree_with_the_plain_product():
    sizes = (7, 32, 4)
    assert I.module_works(torch.float32, sizes)          # float32 matrix products exist on every CPU
    for dtype in (torch.float32, torch.bfloat16):
        if I.fused_linear_works(dtype, sizes):              # where a probe passes, the kernel runs and agrees
            x = torch.randn(300, 7).to(dtype)
            w, b = torch.randn(32, 7).to(dtype), torch.randn(32).to(dtype)
            got = I.fused_linear(x, w, b, relu=True).float()
            want = torch.relu(x.double() @ w.double().T + b.double())
            assert float((got - want).abs().max()) <= 0.05 * float(want.abs().max())


def test_bfloat16_is_used_only_where_the_cpu_has_it(monkeypatch, caplog):
    monkeypatch.setattr(D, "native_bfloat16", lambda: False)
    monkeypatch.setattr(I, "_warned", set())
    m32, m16 = _small_model(2), _small_model(2, predict_dtype="bfloat16")
    m16.set_weights(m32.get_weights(), version=1)
    with caplog.at_level("WARNING", logger=I.__name__):
        assert m16.predict_path == m32.predict_path and m16.predict_path.endswith("-float32")
    assert any("no native bfloat16" in r.message for r in caplog.records)
    monkeypatch.setattr(D, "native_bfloat16", lambda: True)
    m16.set_weights(m32.get_weights(), version=2)              # a fresh prediction copy
    assert m16.predict_path.endswith("-bf16")


def test_bfloat16_prediction_follows_float32(monkeypatch):
    monkeypatch.setattr(D, "native_bfloat16", lambda: True)    # the bfloat16 copy, emulated where need be
    m32, m16 = _small_model(2), _small_model(2, predict_dtype="bfloat16")
    m16.set_weights(m32.get_weights(), version=1)
    rng = np.random.default_rng(11)
    s, a = rng.uniform(-1, 1, (200, 3)).astype(np.float32), rng.uniform(-1, 1, (200, 2)).astype(np.float32)
    d32, d16 = m32.predict(s, a) - s, m16.predict(s, a) - s
    assert m16.predict_path in ("fused-bf16", "module-bf16") and m16._predict_net.dtype == torch.bfloat16
    assert m32.predict_path in ("fused-float32", "module-float32") and m32._predict_net.module is m32.net
    err = np.abs(d16 - d32) / m32.out_norm.std
    assert 0 < err.max() < 0.05               # bfloat16 rounding (8-bit mantissa), in units of the target std
    with pytest.raises(ValueError, match="model.predict_dtype"):
        DynamicsConfig(predict_dtype="float16")


def test_cpuinfo_parse_and_native_bfloat16(monkeypatch):
    text = ("processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu sse avx2 fma\n\n"
            "processor\t: 1\nmodel name\t: other\nflags\t\t: avx512f\n")
    info = hardware.parse_cpuinfo(text)
    assert info["model"] == "AMD EPYC 7B13"
    assert info["flags"] == {"avx2": True, "avx512f": False, "avx512_bf16": False, "amx_tile": False,
                             "amx_bf16": False}
    monkeypatch.setattr(hardware, "cpu_info", lambda: info)
    assert not hardware.native_bfloat16()
    amx = hardware.parse_cpuinfo("model name: Xeon\nflags: avx2 avx512f amx_tile amx_bf16\n")
    monkeypatch.setattr(hardware, "cpu_info", lambda: amx)
    assert hardware.native_bfloat16()
