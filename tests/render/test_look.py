"""Each Look option changes the image in the expected direction; the CLI writes a session."""

from __future__ import annotations

import numpy as np
import pytest

from runecal.cli import main
from runecal.render import Look, read_truth, render_view
from runecal.targets.model import write_target

BASE = Look(supersample=2, noise_sigma=0.0, blur_sigma_px=0.0, dtype="float32")
POSE = np.array([0.2, -0.1, 0.0, -117.0, -60.0, 420.0])


def render(cam, tgt, **kw):
    return render_view(tgt, cam, POSE, BASE.replace(**kw), np.random.default_rng(0))[0].astype(float)


def test_noise_levels(distorted_small, rune_target):
    flat = render(distorted_small, rune_target)
    noisy = render(distorted_small, rune_target, noise_sigma=4.0)
    d = (noisy - flat) * 255
    assert abs(d.std() - 4.0) < 0.3  # 76800 samples: the std is known to ~0.3 %
    shot = render(distorted_small, rune_target, shot_noise=2.0)
    e = (shot - flat) * 255
    bright, dark = flat > 0.8, flat < 0.2
    # variance 2 * I: sqrt(2 * 0.85 * 255) ~ 20.8 on paper, sqrt(2 * 0.08 * 255) ~ 6.4 on ink
    assert abs(e[bright].std() - np.sqrt(2 * 0.85 * 255)) < 1.5
    assert e[dark].std() < 0.5 * e[bright].std()


def test_blur_and_defocus_soften_edges(distorted_small, rune_target):
    grad = [np.abs(np.diff(render(distorted_small, rune_target, **kw), axis=1)).max()
            for kw in ({}, {"blur_sigma_px": 1.0}, {"defocus_px": 2.0})]
    assert grad[1] < 0.7 * grad[0] and grad[2] < 0.7 * grad[0]


def test_illumination_gradient_and_vignetting(distorted_small, rune_target):
    base = render(distorted_small, rune_target)
    g = render(distorted_small, rune_target, gradient=0.2, gradient_deg=0.0)
    d = (g - base) * 255
    # +0.2 grey level per pixel along +u from the centre
    assert np.allclose(d[:, 300] - d[:, 20], 0.2 * 280, atol=0.5)
    v = render(distorted_small, rune_target, vignetting=0.4)
    ratio = v / np.maximum(base, 1e-6)
    assert ratio[120, 160] > 0.99 and ratio[0, 0] < 0.7 and ratio[239, 319] < 0.7


def test_gamma_jpeg_dtype(distorted_small, rune_target):
    lin = render(distorted_small, rune_target)
    gam = render(distorted_small, rune_target, gamma=2.2)
    mid = (lin > 0.2) & (lin < 0.5)
    assert np.allclose(gam[mid], lin[mid] ** (1 / 2.2), atol=1e-6)
    look8 = BASE.replace(dtype="uint8")
    a = render_view(rune_target, distorted_small, POSE, look8)[0].astype(float)
    errs = [np.abs(render_view(rune_target, distorted_small, POSE, look8.replace(jpeg_quality=q))[0] - a).mean()
            for q in (95, 30)]
    assert 0 < errs[0] < errs[1]
    im16 = render_view(rune_target, distorted_small, POSE, BASE.replace(dtype="uint16"))[0]
    assert im16.dtype == np.uint16 and abs(im16.astype(float) / 65535 - lin).max() < 1e-4


@pytest.mark.parametrize("kind", ["texture", "photo"])
def test_cluttered_backgrounds(distorted_small, rune_target, kind):
    far = np.array([0, 0, 0, -117.0, -60.0, 1500.0])  # small sheet: mostly background
    flat = render_view(rune_target, distorted_small, far, BASE)[0]
    clut = render_view(rune_target, distorted_small, far, BASE.replace(background=kind), np.random.default_rng(1))[0]
    corner = np.s_[:40, :60]
    assert flat[corner].std() < 1e-6 < 0.02 < clut[corner].std()


def test_cli_writes_session(tmp_path, rune_target, capsys):
    tfile = tmp_path / "t.json"
    write_target(tfile, rune_target)
    rc = main(["render", "--target", str(tfile), "--camera", "builtin:small", "--views", "1", "--seed", "4",
               "--supersample", "2", "--occlude-fraction", "0.2", "-o", str(tmp_path / "out"), "--quiet"])
    assert rc == 0
    truths, meta = read_truth(tmp_path / "out")
    assert len(truths) == 1 and meta["meta"]["seed"] == 4 and meta["look"]["occlude_fraction"] == 0.2
    assert (tmp_path / "out" / "camera.yaml").is_file() and (tmp_path / "out" / "view_000.png").is_file()
    assert "wrote 1 images" in capsys.readouterr().out
    rc = main(["render", "--target", str(tmp_path / "missing.json"), "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "not found" in err
    rc = main(["render", "--target", str(tfile), "--jpeg-quality", "50", "--dtype", "uint16", "-o", str(tmp_path / "y")])
    assert rc == 2 and "jpeg_quality" in capsys.readouterr().err


def test_cli_options_table_matches_look_and_imports_nothing_heavy():
    """The CLI's static option table lists every Look field with Look's default, and building
    the parser imports neither numpy-heavy render modules nor runecal.render.look."""
    import dataclasses
    import subprocess
    import sys

    from runecal.commands.render import LOOK_OPTIONS

    fields = {f.name: f.default for f in dataclasses.fields(Look)}
    assert set(LOOK_OPTIONS) == set(fields)
    assert all(LOOK_OPTIONS[k][2] == v for k, v in fields.items())
    code = ("import argparse, sys; from runecal.commands import render as r; p = argparse.ArgumentParser(); "
            "r.add_arguments(p); p.parse_args(['--target', 't', '-o', 'x', '--psf', 'continuous']); "
            "print(any(m.startswith('runecal.render') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
