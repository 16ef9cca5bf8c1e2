"""Command line: ``python -m thesislib regenerate [...]``."""

from __future__ import annotations

import argparse
import sys

from .presets import PRESET_NAMES
from .regenerate import NOTEBOOKS, regenerate
from .sweep import EXECUTORS
from .utils import DEVICES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m thesislib",
                                description="Reproduce 'On Zero-Shot Reinforcement Learning'.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("regenerate", help="execute chapter notebooks and write figures/tables",
                       description="Execute the chapter notebooks with papermill and write "
                                   "figures (PDF+PNG), tables (CSV+LaTeX) and values.json.")
    r.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help="run size (default: %(default)s)")
    r.add_argument("--chapters", nargs="+", type=int, choices=sorted(NOTEBOOKS), metavar="N",
                   help=f"chapters to run, from {sorted(NOTEBOOKS)} (default: every chapter "
                        "whose notebook exists)")
    r.add_argument("--device", default="auto", choices=DEVICES)
    r.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="where runs are computed (default: a local process pool)")
    r.add_argument("--out", default=None,
                   help="figures folder (default: figures/ for the default preset, "
                        "_build/figures-<preset>/ otherwise)")
    r.add_argument("--results", default=None,
                   help="results cache (default: $THESISLIB_RESULTS or ./results)")
    r.add_argument("--build", default=None, help="executed notebooks (default: _build/<preset>/)")
    r.add_argument("--no-progress", action="store_true", help="no per-cell progress bar")
    c = sub.add_parser("collect", help="collect a preset's offline datasets (ExORL format)",
                       description="Collect RANDOM/DIAYN/RND datasets for the preset's domains into "
                                   "<root>/<domain>/<agent>/buffer (resumable).")
    c.add_argument("--preset", default="default", choices=PRESET_NAMES)
    c.add_argument("--root", default=None, help="dataset root (default: $THESISLIB_EXORL_ROOT or ./datasets)")
    c.add_argument("--domains", nargs="+", default=None)
    c.add_argument("--agents", nargs="+", default=None, choices=["random", "diayn", "rnd"])
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "regenerate":
        outcomes = regenerate(preset=args.preset, chapters=args.chapters, device=args.device,
                              executor=args.executor, out=args.out, build=args.build,
                              results=args.results, progress=not args.no_progress)
        if not outcomes:
            print("no chapter notebooks found", file=sys.stderr)
            return 2
        return 0 if all(o.status == "ok" for o in outcomes) else 1
    if args.command == "collect":
        import os

        from .data.collect import COLLECTION_TASK, collect_preset

        bad = [d for d in args.domains or [] if d not in COLLECTION_TASK]
        if bad:
            print(f"unknown domain(s) {bad}; choose from {sorted(COLLECTION_TASK)}", file=sys.stderr)
            return 2
        root = args.root or os.environ.get("THESISLIB_EXORL_ROOT", "datasets")
        collect_preset(args.preset, root, domains=args.domains, agents=args.agents)
        return 0
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
