"""Start-up cost: each command imports only what it uses.

``runecal --help``, ``--version`` and a command's ``--help`` parse arguments only, so they must
not load the numerical stack (cv2, scipy, mrcal, matplotlib: 0.2-0.6 s of CPU each on a cold
start). The detector's per-image path must not pull in ``scipy.spatial`` (0.3-0.5 s on its first
import, paid by the first image of every process and every worker).
Behavioural checks on ``sys.modules`` in a fresh interpreter, not timings.
"""

import json
import subprocess
import sys

import pytest

from runecal.cli import COMMANDS

HEAVY = ("cv2", "scipy", "mrcal", "matplotlib")

_PROBE = """
import json, sys
from runecal.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {heavy!r})), file=sys.stderr)
"""


def _modules_after(argv):
    r = subprocess.run([sys.executable, "-c", _PROBE.format(argv=argv, heavy=HEAVY + ("numpy",))],
                       capture_output=True, text=True, timeout=120)
    return set(json.loads(r.stderr.strip().splitlines()[-1])), r.stdout


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["detect", "--help"]])
def test_help_and_version_load_no_numerical_library(argv):
    mods, out = _modules_after(argv)
    assert "runecal" in out
    assert not {m.split(".")[0] for m in mods} & set(HEAVY + ("numpy",)), mods


@pytest.mark.parametrize("name", [name for name, _ in COMMANDS])
def test_command_help_loads_only_what_its_options_need(name):
    mods, out = _modules_after([name, "--help"])
    assert f"runecal {name}" in out
    assert not {m.split(".")[0] for m in mods} & set(HEAVY), mods


def test_arguments_of_the_chosen_command_only():
    from runecal.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["detect", "--target", "t.json", "a.png", "-o", "d.json", "-j", "3"])
    assert (args.command, args.jobs, args.images) == ("detect", 3, ["a.png"])
    sub = parser._subparsers._group_actions[0]
    assert sub._pending and "detect" not in sub._pending  # the others were never built
    cal = sub.complete("calibrate")
    assert any("--model" in a.option_strings for a in cal._actions)


_DETECT_ONE = """
import sys
import numpy as np
from runecal.camera import builtin_camera
from runecal.detect.pipeline import detect_image
from runecal.render import Look, render_view
from runecal.targets.layout import rune_board
target = rune_board()
cam = builtin_camera("strong")
rt = np.array([0.3, -0.2, 0.05, -100.0, -140.0, 420.0])
img = render_view(target, cam, rt, Look(), np.random.default_rng(5))[0]
before = set(sys.modules)
det = detect_image(img, target)
print(len(det.tags), int("scipy.spatial" in sys.modules))
"""


def test_detecting_an_image_does_not_import_scipy_spatial():
    r = subprocess.run([sys.executable, "-c", _DETECT_ONE], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    n_tags, spatial = map(int, r.stdout.split())
    assert n_tags >= 1  # a real detection ran
    assert spatial == 0
