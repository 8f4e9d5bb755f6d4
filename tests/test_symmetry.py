"""The public certificate API on hand-made transformations, and every appendix example at a tiny
size (each run as the script a user types, its verdict read from its results.json)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch.testing import assert_close

from lerobot_orbit.audit.symmetry import (
    certify_views,
    fit_regressor,
    orbit_dispersion,
    predict_views,
    split_rows,
    tv_dispersion,
)

REPO = Path(__file__).resolve().parents[1]


def data(n=600, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 4, generator=g, dtype=torch.float64)
    return x, (x**2).sum(-1)  # invariant under coordinate permutations and sign flips


def test_identical_views_are_bijective_and_shuffled_ones_a_quotient():
    x, y = data()
    train, test = split_rows(len(x), 200, 0)
    same = certify_views(torch.stack([x, x.clone()]), y, train, test, lift=lambda v: v**2)
    assert same["verdict"] == "bijective" and same["r2_joint"] > 0.999 and same["task_r2_gap"] == 0.0
    g = torch.Generator().manual_seed(1)
    perm = torch.argsort(torch.rand(len(x), 4, generator=g), -1)
    shuffled = torch.stack([x, torch.gather(x, 1, perm)])
    cert = certify_views(shuffled, y, train, test, lift=lambda v: v**2)
    assert cert["verdict"] == "quotient" and cert["r2_joint"] < 0.5 and cert["task_r2_gap"] < 0.01
    # a view that loses what the target needs fails parity
    lossy = torch.stack([x, torch.cat([x[:, :2], torch.zeros(len(x), 2, dtype=x.dtype)], 1)])
    assert certify_views(lossy, y, train, test, lift=lambda v: v**2)["verdict"] == "rejected"


def test_dispersions_by_hand():
    preds = torch.tensor([[1.0, 5.0], [3.0, 5.0]])  # (K=2, N=2)
    assert_close(orbit_dispersion(preds), torch.tensor([1.0, 0.0]))
    probs = torch.tensor([[[1.0, 0.0]], [[0.0, 1.0]], [[1.0, 0.0]]])  # (K=3, N=1, C=2)
    assert_close(tv_dispersion(probs), torch.tensor([2.0 / 3.0]))  # pairs: 1, 0, 1


@pytest.mark.slow
def test_repair_reduces_dispersion_against_the_teacher():
    torch.set_grad_enabled(False)  # as an evaluation CLI earlier in the same process leaves it
    x, y = data(800)
    g = torch.Generator().manual_seed(2)
    views = torch.stack(
        [x] + [torch.gather(x, 1, torch.argsort(torch.rand(800, 4, generator=g), -1)) for _ in range(3)]
    )
    teacher = fit_regressor(views[:, :600], y[:600], "teacher", steps=300)
    repaired = fit_regressor(views[:, :600], y[:600], "repaired", 16.0, steps=300)
    d_t = orbit_dispersion(predict_views(teacher, views[:, 600:])).mean()
    d_r = orbit_dispersion(predict_views(repaired, views[:, 600:])).mean()
    torch.set_grad_enabled(True)
    assert d_r < 0.5 * d_t, (float(d_t), float(d_r))


def run_example(name, tmp_path, *args):
    out = tmp_path / name
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "examples" / "appendix" / f"{name}.py"),
            "--out",
            str(out),
            "--seeds",
            "0",
            *args,
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "results.json").read_text())


@pytest.mark.parametrize(
    "name,args,verdict",
    [
        ("kepler", ["--n", "300", "--steps", "50"], "bijective"),
        ("lorenz", ["--n", "300", "--steps", "50"], "bijective"),
        ("circular_shift", ["--n", "900", "--steps", "50"], "quotient"),
        ("node_permutation", ["--n", "2400", "--steps", "50"], "quotient"),
    ],
)
@pytest.mark.slow
def test_appendix_axis_verdicts(name, args, verdict, tmp_path):
    result = run_example(name, tmp_path, *args)
    assert result["verdict"] == verdict, result["per_seed"][0]
    dispersion = result["summary"]["dispersion_teacher"]["mean"]
    if verdict == "bijective":  # the featurisation removes the nuisance: round-off only
        assert dispersion < 1e-9, dispersion
    else:
        assert dispersion > 1e-4, dispersion


@pytest.mark.slow
def test_lennard_jones_rdf_makes_and_flatten_breaks(tmp_path):
    # at fewer configurations the accuracy CI of the RDF student is wider than epsilon (0.02)
    result = run_example("lennard_jones", tmp_path, "--n", "900", "--sweeps", "20", "--steps", "300")
    enc = result["encoders"]
    assert enc["rdf_sigma0.01"]["verdict"] == "MAKE", enc["rdf_sigma0.01"]
    assert enc["flatten_sigma0.01"]["verdict"] == "BREAK", enc["flatten_sigma0.01"]
    flat = enc["flatten_sigma0.01"]
    assert flat["acc_student"]["mean"] < flat["acc_base"]["mean"] - 0.1
