"""Shared command-line plumbing of the scenario scripts (not a public module)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def parser(description: str, out: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--model", default="humanoid", help="MJCF/URDF path or 'humanoid'")
    p.add_argument("--params", default=None, help="parameter file (JSON) to apply")
    p.add_argument("--out", default=out, help="output directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def load(model: str):
    from jaxsim.load import load_mjmodel

    return load_mjmodel(model)


def report(paths: dict, summary: dict) -> None:
    print(json.dumps(summary, indent=2))
    print(f"trajectory: {paths['trajectory']}")
    print(f"summary:    {paths['summary']}")
    for p in paths["plots"]:
        print(f"plot:       {p}")
