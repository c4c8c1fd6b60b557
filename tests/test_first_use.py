"""What a new user hit (issue 33): figures in a notebook, output paths checked before the run,
inputs that should not run, Ctrl-C in a sweep, the sweep's progress lines and `jaxad fit
--quick`. Nothing here compiles a simulation: a run that must not start is replaced by one that
fails the test."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


# --- figures in a notebook ----------------------------------------------------------------------


def test_importing_the_plots_keeps_the_notebooks_backend():
    """A Jupyter kernel selects its inline backend before the user's imports; importing
    jaxad.plot switched it to Agg, so a notebook showed no figure. Here a non-default backend
    (svg, which needs no display) stands in for the kernel's."""
    script = ("import matplotlib; before = matplotlib.get_backend(); import jaxad.plot; "
              "print(before, matplotlib.get_backend())")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "svg", "PYTHONPATH": str(ROOT)},
                          timeout=120, check=True)
    assert done.stdout.split() == ["svg", "svg"], done.stdout
