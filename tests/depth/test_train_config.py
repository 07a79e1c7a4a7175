"""train-depth refuses bad options at start, naming the option and what it takes: in
``TrainConfig`` for the options alone, at the start of ``train()`` for what needs the data
(a batch larger than the training split), and through the CLI as exit 2 with nothing written."""

from __future__ import annotations

import math

import pytest
import torch
from _cli import run_cli

from depth.train import TrainConfig, build_datasets, train


def _config(**overrides) -> TrainConfig:
    return TrainConfig(**{"data": "d", "out": "o", **overrides})


# (overrides, the option the message must name, another word it must hold)
REFUSED = [
    ({"max_depth": 0.1}, "--max-depth", "--min-depth"),
    ({"min_depth": 20.0, "max_depth": 10.0}, "--max-depth", "above"),
    ({"min_depth": 0.0}, "--min-depth", "positive"),
    ({"min_depth": -1.0}, "--min-depth", "positive"),
    ({"max_depth": math.inf}, "--max-depth", "above"),
    ({"checkpoint_every": 0}, "--checkpoint-every", "at least 1"),
    ({"log_every": 0}, "--log-every", "at least 1"),
    ({"log_every": -5}, "--log-every", "at least 1"),
    ({"max_steps": -1}, "--max-steps", "0 or more"),
    ({"time_budget_min": -0.5}, "--time-budget-min", "0 or more"),
    ({"lr": 0.0}, "--lr", "positive"),
    ({"lr": -1e-4}, "--lr", "positive"),
    ({"lr": math.nan}, "--lr", "positive"),
    ({"lr_drop": 0.0}, "--lr-drop", "(0, 1]"),
    ({"lr_drop": 1.5}, "--lr-drop", "(0, 1]"),
    ({"weight_decay": -0.01}, "--weight-decay", "0 or more"),
    ({"clip_grad": -1.0}, "--clip-grad", "0 or more"),
    ({"distill_ramp_steps": -10}, "--distill-ramp-steps", "0 or more"),
    ({"val_images": -1}, "--val-images", "0 or more"),
    ({"workers": -1}, "--workers", "0 or more"),
    ({"threads": -2}, "--threads", "0 or more"),
    ({"device": "gpu"}, "--device", "cpu or cuda"),
    ({"views_forward": "both"}, "--views-forward", "separate, joint"),
    ({"sp_smooth": "none"}, "--sp-smooth", "restored, permuted"),
    ({"rc_distill": "nearest"}, "--rc-distill", "box, exact"),
    ({"detach": "both"}, "--detach", "none, teacher, student"),
]


@pytest.mark.parametrize(
    "overrides, option, words",
    REFUSED,
    ids=[",".join(f"{k}={v}" for k, v in o.items()) for o, _, _ in REFUSED],
)
def test_bad_option_is_refused_naming_it(overrides, option, words):
    with pytest.raises(ValueError) as err:
        _config(**overrides)
    assert option in str(err.value) and words in str(err.value), str(err.value)


@pytest.mark.parametrize(
    "overrides",
    [
        {"lr_drop": 1.0},
        {"max_steps": 0, "time_budget_min": 0.0, "clip_grad": 0.0, "weight_decay": 0.0},
        {"val_images": 0, "workers": 0, "threads": 0},
        {"checkpoint_every": 1, "log_every": 1},
        {"min_depth": 0.5, "max_depth": 10.0},
    ],
)
def test_edge_values_that_mean_off_or_all_are_accepted(overrides):
    cfg = _config(**overrides)
    assert all(getattr(cfg, k) == v for k, v in overrides.items())


def test_every_problem_is_named_at_once():
    with pytest.raises(ValueError) as err:
        _config(lr=0.0, workers=-1, log_every=0)
    assert all(o in str(err.value) for o in ("--lr", "--workers", "--log-every"))


def test_cuda_without_a_cuda_device_suggests_cpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match=r"--device cuda.*--device cpu"):
        _config(device="cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert _config(device="cuda").device == "cuda"


@pytest.mark.parametrize("name", ["views_forward", "sp_smooth", "rc_distill", "detach"])
def test_objective_choices_are_checked_at_start(name):
    from depth.objective import CHOICES

    for value in CHOICES[name]:
        assert getattr(_config(**{name: value}), name) == value
    with pytest.raises(ValueError, match=f"--{name.replace('_', '-')} must be one of"):
        _config(**{name: "bogus"})


def _street_config(street_data, tmp_path, **overrides) -> TrainConfig:
    base = dict(
        data=str(street_data), out=str(tmp_path / "run"), height=64, width=96, workers=0,
        preload=False, progress=False, threads=1,
    )  # fmt: skip
    return TrainConfig(**{**base, **overrides})


def test_batch_larger_than_the_split_is_refused_before_writing(street_data, tmp_path):
    cfg = _street_config(street_data, tmp_path, batch_size=64)
    n = len(build_datasets(cfg)[0])
    assert n < 64
    with pytest.raises(ValueError) as err:
        train(cfg)
    msg = str(err.value)
    assert "--batch-size 64" in msg and f"({n} samples" in msg and f"--batch-size {n}" in msg
    assert not (tmp_path / "run").exists()


def _cli(*args):
    return run_cli("train-depth", *args)


def test_cli_refuses_with_exit_2_and_writes_nothing(street_data, tmp_path):
    # One option refused by TrainConfig, one by the data check at the start of train().
    bad_lr = tmp_path / "bad_lr"
    r = _cli("--data", str(street_data), "--out", str(bad_lr), "--lr", "0")
    assert r.returncode == 2, r.stderr
    assert "simdepth train-depth: error:" in r.stderr and "--lr must be" in r.stderr, r.stderr
    assert not bad_lr.exists()
    big = tmp_path / "big_batch"
    r = _cli(
        "--data", str(street_data), "--out", str(big), "--batch-size", "64", "--height", "64",
        "--width", "96", "--no-preload", "--no-progress", "--workers", "0", "--threads", "1",
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "--batch-size 64 is larger than the training split" in r.stderr, r.stderr
    assert not (big / "config.json").exists() and not big.exists()


def test_warmup_ramps_the_learning_rate_then_the_paper_schedule_follows():
    from depth.train import learning_rate

    cfg = _config(lr=1e-4, warmup_steps=10)
    lrs = [learning_rate(cfg, step, 100) for step in range(100)]
    assert lrs[0] == pytest.approx(1e-5) and lrs[4] == pytest.approx(5e-5)
    assert lrs[9] == lrs[74] == pytest.approx(1e-4) and lrs[75] == pytest.approx(1e-5)
    assert [learning_rate(_config(lr=1e-4), s, 100) for s in (0, 74, 75)] == pytest.approx(
        [1e-4, 1e-4, 1e-5]
    )


def test_distillation_ramp_scales_lambda_from_zero():
    from depth.train import distill_scale

    cfg = _config(distill_ramp_steps=4)
    assert [distill_scale(cfg, s) for s in range(6)] == pytest.approx([0.25, 0.5, 0.75, 1, 1, 1])
    assert distill_scale(_config(), 0) == 1.0


def test_auto_precision_is_bf16_for_the_grid_decoder_and_fp32_for_the_unet(monkeypatch):
    from depth import hardware

    monkeypatch.setattr(hardware, "_cpu_has_native_bf16", lambda: True)
    assert _config().precision == "bf16"  # BDEdepth: grid decoder
    assert _config(preset="monodepth2").precision == "fp32"
    assert _config(decoder="unet", full_scale=False).precision == "fp32"  # ours w/o DEDNet
    assert _config(preset="monodepth2", decoder="grid").precision == "bf16"
    assert _config(preset="monodepth2", precision="bf16").precision == "bf16"  # asked for


def test_auto_precision_is_fp32_where_bf16_would_be_emulated(monkeypatch):
    from depth import hardware

    monkeypatch.setattr(hardware, "_cpu_has_native_bf16", lambda: False)
    assert _config().precision == "fp32"
    assert _config(preset="monodepth2").precision == "fp32"
    assert _config(precision="bf16").precision == "bf16"  # asked for: kept


@pytest.mark.parametrize(
    ("flags", "native"),
    [
        ("fpu avx2 avx512f avx512bw avx512vl", False),  # AVX-512 alone: bf16 is emulated
        ("fpu avx512f avx512_bf16", True),
        ("fpu avx512f amx_tile amx_bf16", True),
    ],
)
def test_native_bf16_is_read_off_the_cpu_flags(tmp_path, monkeypatch, flags, native):
    from depth import hardware

    info = tmp_path / "cpuinfo"
    info.write_text(f"processor\t: 0\nmodel name\t: test\nflags\t\t: {flags}\n\n")
    assert hardware.cpu_flags(info) == set(flags.split())
    assert hardware.cpu_flags(tmp_path / "missing") == set()
    monkeypatch.setattr(hardware, "cpu_flags", lambda: set(flags.split()))
    hardware._cpu_has_native_bf16.cache_clear()
    try:
        assert hardware.native_bf16("cpu") is native
    finally:
        hardware._cpu_has_native_bf16.cache_clear()
