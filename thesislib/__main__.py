"""Command line: ``python -m thesislib regenerate|collect|coverage|site [...]``."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from .presets import PRESET_NAMES
from .regenerate import NOTEBOOKS, regenerate
from .sweep import EXECUTORS, SUBMITIT_CLUSTERS, SlurmUnavailableError, check_submitit_options
from .utils import DEVICES, DeviceUnavailableError

#: what ``--device`` means, for the help of every subcommand that has it
DEVICE_HELP = ("where the torch runs compute: 'auto' (default) picks CUDA when the machine that runs "
               "the notebook has a GPU, else the CPU; 'cuda' without a GPU is an error before any "
               "notebook starts (with --executor submitit/ray it is checked on the workers instead); "
               "'cpu' never uses a GPU. The device is part of each run's cache key")
#: ``collect --preset default``'s size and time, for its help: 100 episodes per (domain,
#: agent); README "Datasets": RND/DIAYN ~350 env steps/s on the maze, ~150 elsewhere
COLLECT_DEFAULT_TIME = "about 1 h 45 min on a CPU for all five domains (an estimate)"

# CLI flag -> submitit option
SLURM_FLAGS = {"slurm_cluster": "cluster", "slurm_partition": "slurm_partition", "slurm_time": "timeout_min",
               "gpus_per_node": "gpus_per_node", "mem_gb": "mem_gb", "cpus_per_task": "cpus_per_task"}


def _positive(kind):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a positive {kind.__name__}, got {text!r}") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"expected a positive {kind.__name__}, got {text!r}")
        return value
    return parse


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected 0 or more, got {text!r}")
    return value


def executor_options(args, parser: argparse.ArgumentParser) -> dict:
    """submitit options from ``--executor-config`` and the Slurm flags (flags win)."""
    options: dict = {}
    if args.executor_config:
        try:
            with open(args.executor_config) as fh:
                options = json.load(fh)
        except OSError as err:
            parser.error(f"--executor-config: cannot read {args.executor_config}: {err.strerror}")
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            parser.error(f"--executor-config: {args.executor_config} is not valid JSON ({err})")
        if not isinstance(options, dict):
            parser.error(f"--executor-config: {args.executor_config} must hold a JSON object, "
                         'e.g. {"slurm_partition": "gpu", "timeout_min": 600}')
    options.update({opt: getattr(args, flag) for flag, opt in SLURM_FLAGS.items()
                    if getattr(args, flag) is not None})
    if options and args.executor != "submitit":
        parser.error(f"the Slurm options ({', '.join(sorted(options))}) need --executor submitit")
    try:
        return check_submitit_options(options)
    except ValueError as err:
        parser.error(f"--executor-config: {err}" if args.executor_config else str(err))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m thesislib",
                                description="Reproduce 'On Zero-Shot Reinforcement Learning'.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("regenerate", help="execute chapter notebooks and write figures/tables",
                       description="Execute the chapter notebooks with papermill and write "
                                   "figures (PDF+PNG), tables (CSV+LaTeX) and values.json. "
                                   "Each notebook is a jupytext pair: regenerate runs the .py "
                                   "(notebooks/chNN_*.py), never the .ipynb, and stops with an "
                                   "error when an .ipynb was edited after its .py (sync the pair "
                                   "with 'jupytext --sync' first). It prints a line per finished "
                                   "run of each sweep (runs done/total, the run, elapsed, ETA).")
    r.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help="run size (default: %(default)s)")
    r.add_argument("--chapters", nargs="+", type=int, choices=sorted(NOTEBOOKS), metavar="N",
                   help=f"chapters to run, from {sorted(NOTEBOOKS)} (default: every chapter "
                        "whose notebook exists)")
    r.add_argument("--device", default="auto", choices=DEVICES, help=DEVICE_HELP)
    r.add_argument("--executor", default="local", choices=EXECUTORS,
                   help="where runs are computed (default: a local process pool)")
    r.add_argument("--out", default=None,
                   help="figures folder (default: figures/ for the default preset, "
                        "_build/figures-<preset>/ otherwise)")
    r.add_argument("--results", default=None,
                   help="results cache (default: $THESISLIB_RESULTS or ./results)")
    r.add_argument("--build", default=None, help="executed notebooks (default: _build/<preset>/)")
    r.add_argument("--no-progress", action="store_true",
                   help="no per-cell progress bar (the per-run lines are still printed)")
    g = r.add_argument_group("submitit / Slurm", "with --executor submitit; a Slurm job per run")
    g.add_argument("--slurm-cluster", choices=SUBMITIT_CLUSTERS, default=None,
                   help="'slurm' (default; an error where there is no Slurm), or submitit's "
                        "'local' (subprocesses) / 'debug' (in the kernel) executors")
    g.add_argument("--slurm-partition", default=None, metavar="NAME", help="Slurm partition")
    g.add_argument("--slurm-time", type=_positive(int), default=None, metavar="MINUTES",
                   help="time limit per run (required on Slurm: its default limit kills long runs)")
    g.add_argument("--gpus-per-node", type=_non_negative_int, default=None, metavar="N")
    g.add_argument("--mem-gb", type=_positive(float), default=None, metavar="GB")
    g.add_argument("--cpus-per-task", type=_positive(int), default=None, metavar="N")
    g.add_argument("--executor-config", default=None, metavar="FILE.json",
                   help="submitit options as a JSON object (keys: cluster, slurm_partition, "
                        "slurm_account, slurm_qos, slurm_constraint, timeout_min, gpus_per_node, "
                        "mem_gb, cpus_per_task, folder); the flags above override it")
    from .data.collect import COLLECTION_TASK

    domains = sorted(COLLECTION_TASK)
    c = sub.add_parser("collect", help="collect a preset's offline datasets (ExORL format)",
                       description="Collect RANDOM/DIAYN/RND datasets for the preset's domains into "
                                   "<root>/<domain>/<agent>/buffer (resumable). The preset defaults "
                                   f"to 'default': 100 episodes per domain and agent, {COLLECT_DEFAULT_TIME}; "
                                   "'--preset smoke' takes seconds.")
    c.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help=f"dataset size (default: %(default)s, {COLLECT_DEFAULT_TIME})")
    c.add_argument("--root", default=None, help="dataset root (default: $THESISLIB_EXORL_ROOT or ./datasets)")
    c.add_argument("--domains", nargs="+", default=None, metavar="DOMAIN",
                   help=f"domains to collect, from: {', '.join(domains)} (default: the preset's, all five)")
    c.add_argument("--agents", nargs="+", default=None, choices=["random", "diayn", "rnd"],
                   help="exploration agents (default: all three)")
    v = sub.add_parser("coverage", help="draw the maze state-coverage figure (App. B) -> figures/datasets/",
                       description="Collect (or reuse) RANDOM, DIAYN and RND point-mass-maze datasets "
                                   "of equal size and draw the thesis's state-coverage heat maps "
                                   "(maze_coverage.pdf/.png and .json). The same code as "
                                   "'python -m thesislib.data.coverage'.")
    v.add_argument("--episodes", type=_positive(int), default=20,
                   help="episodes (1,000 transitions each) per dataset (default: %(default)s)")
    v.add_argument("--root", default=None,
                   help="dataset root (default: $THESISLIB_EXORL_ROOT or ./datasets); real ExORL "
                        "downloads there are drawn as they are")
    v.add_argument("--out", default="figures/datasets", help="figure folder (default: %(default)s)")
    v.add_argument("--hidden", type=_positive(int), default=256,
                   help="width of the RND/DIAYN networks (default: %(default)s)")
    s = sub.add_parser("site", help="build the static site of the reproduction (_build/site/)",
                       description="Build a static HTML site from the committed outputs: an index with "
                                   "every chapter's status and a page per chapter with its executed "
                                   "notebook, figures beside the thesis's captions and its verdicts. "
                                   "Nothing is fetched from the network.")
    s.add_argument("--out", default=None, help="site folder (default: _build/site/)")
    s.add_argument("--figures", default=None,
                   help="folder of chNN/ outputs to build from (default: figures/)")
    s.add_argument("--captions-from", default=None, metavar="THESIS.tex",
                   help="first re-extract the thesis's figure/table numbers and captions from this "
                        "thesis.tex into thesislib/reference/thesis_artefacts.csv")
    return p


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "regenerate":
        options = executor_options(args, parser)
        # a SIGTERM (kill, scancel) stops the kernel and its workers as Ctrl-C does
        main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _interrupt) if main_thread else None
        try:
            outcomes = regenerate(preset=args.preset, chapters=args.chapters, device=args.device,
                                  executor=args.executor, out=args.out, build=args.build,
                                  results=args.results, progress=not args.no_progress,
                                  executor_options=options)
        except KeyboardInterrupt:
            print("\n[thesislib] interrupted: the notebook's kernel and its workers were stopped; "
                  "finished runs are cached and the interrupted chapter's figures are unchanged",
                  file=sys.stderr, flush=True)
            return 130
        except (SlurmUnavailableError, DeviceUnavailableError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        finally:
            if main_thread:
                signal.signal(signal.SIGTERM, previous)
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
    if args.command == "coverage":
        import os

        from .data import coverage

        root = args.root or os.environ.get("THESISLIB_EXORL_ROOT", "datasets")
        coverage.main(["--episodes", str(args.episodes), "--root", root, "--out", args.out,
                       "--hidden", str(args.hidden)])
        return 0
    if args.command == "site":
        import time

        from .site import build_site, site_pages, write_thesis_artefacts

        start = time.perf_counter()
        if args.captions_from:
            print(f"captions: {write_thesis_artefacts(args.captions_from)}")
        out = build_site(args.out, figures=args.figures)
        pages = list(site_pages(out))
        print(f"site: {len(pages)} pages in {out} ({time.perf_counter() - start:.1f} s); "
              f"open {out / 'index.html'}")
        return 0
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
