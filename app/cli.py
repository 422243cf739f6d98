"""The `occluscope` command."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): `occluscope run: error: ...`."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see: {self.prog} --help)\n")


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (e.g. a degenerate lanelet skipped) as one line each on stderr."""
    text = " ".join(str(message).split())
    try:
        print(f"occluscope: warning: {text}", file=file or sys.stderr)
    except (OSError, ValueError):
        pass


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return v


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port {text!r} is not an integer") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port {v} is outside 0..65535")
    return v


def _jobs(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError("--jobs must be at least 1")
    return v


def _engine_args(p: argparse.ArgumentParser) -> None:
    """Where the runs execute and where they stream to (sweep and tune)."""
    p.add_argument("--jobs", "-j", type=_jobs, metavar="N", help="runs at a time (local CPUs)")
    p.add_argument(
        "--engine",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool (default); ray: Ray tasks (pip install 'occluscope[ray]')",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDRESS",
        help="with --engine ray: an existing cluster (host:port, ray://host:port or auto); "
        "default: a local Ray instance of --jobs CPUs",
    )
    p.add_argument(
        "--results",
        metavar="PATH.jsonl",
        help="stream every run to this file as it finishes (one JSON line per run)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="with --results: continue the file, skipping the runs it holds (errors rerun)",
    )


def parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="occluscope",
        description="Occlusion-aware trajectory safety: blind spots, phantom agents, "
        "criticality metrics, closed-loop runs and a browser inspector.",
    )
    from importlib.metadata import version

    ap.add_argument("--version", action="version", version=f"occluscope {version('occluscope')}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sub.add_parser("scenarios", help="list the bundled scenarios")
    sub.add_parser("metrics", help="the metrics, how their limits read, units and ranges")

    thr_help = (
        "occlusion limit NAME=VALUE; maxima: harm, risk, cp, btn; minima: ttc, wttc, "
        "ttce, dce (repeatable)"
    )
    keep_help = (
        "keep obstacles that overlap the ego at the start (by default they are left out: "
        "usually the recorded vehicle the planning problem was made from)"
    )
    r = sub.add_parser("run", help="run one closed-loop simulation and print a summary")
    r.add_argument("scenario", metavar="SCENARIO", help="bundled name or CommonRoad XML path")
    r.add_argument("--threshold", "-t", action="append", metavar="NAME=VALUE", help=thr_help)
    r.add_argument(
        "--no-occlusion",
        action="store_true",
        help="turn the occlusion module off (baseline planner)",
    )
    mem = r.add_mutually_exclusive_group()
    mem.add_argument(
        "--memory",
        action="store_true",
        help="occlusion memory: blind spots seen empty stay empty until a hidden road user "
        "could have reached them (off by default: the paper's memoryless method)",
    )
    mem.add_argument("--no-memory", action="store_true", help="no occlusion memory (default)")
    r.add_argument("--max-time", type=_positive_float, metavar="SECONDS")
    r.add_argument("--keep-overlapping", action="store_true", help=keep_help)
    r.add_argument("--json", metavar="PATH", help="write the run summary as JSON")
    r.add_argument("--record", metavar="PATH.rrd", help="write a Rerun recording")
    r.add_argument("--scenario-dir", metavar="DIR", help=argparse.SUPPRESS)

    s = sub.add_parser("sweep", help="baseline plus threshold settings, in parallel, as a table")
    s.add_argument(
        "scenario",
        nargs="*",
        metavar="SCENARIO_OR_DIR",
        help="bundled names, CommonRoad files, or folders (every *.xml in them)",
    )
    s.add_argument(
        "--paper",
        action="store_true",
        help="the paper's table: its settings on its scenarios 1 and 4, printed beside its numbers",
    )
    s.add_argument(
        "--threshold",
        "-t",
        action="append",
        metavar="NAME=V1,V2,...",
        help="each value is its own run (repeatable)",
    )
    s.add_argument(
        "--memory",
        action="store_true",
        help="run the settings with limits with the occlusion memory (with --no-memory too: "
        "each both ways)",
    )
    s.add_argument(
        "--no-memory",
        action="store_true",
        help="run them without it (the default; with --memory: each both ways)",
    )
    _engine_args(s)
    s.add_argument("--max-time", type=_positive_float, metavar="SECONDS")
    s.add_argument("--keep-overlapping", action="store_true", help=keep_help)
    s.add_argument("--json", metavar="PATH", help="write every run and the summary as JSON")
    s.add_argument("--recordings", metavar="DIR", help="write a .rrd for every failed run")
    s.add_argument("--record-all", action="store_true", help="with --recordings: every run")
    s.add_argument(
        "--summary",
        metavar="PATH.jsonl",
        help="print the table and summary of a results file (no runs)",
    )
    s.add_argument("--scenario-dir", metavar="DIR", help=argparse.SUPPRESS)

    tu = sub.add_parser(
        "tune",
        help="per metric, the loosest limit that avoids every collision with a hidden road user",
    )
    tu.add_argument(
        "scenario",
        nargs="*",
        metavar="SCENARIO_OR_DIR",
        help="bundled families (NAME stands for NAME and NAME-clear), CommonRoad files, "
        "or folders (X.xml and X-clear.xml pair)",
    )
    tu.add_argument(
        "--metric", "-m", action="append", metavar="NAME", help="a metric to tune (repeatable)"
    )
    tu.add_argument(
        "--per-family",
        action="store_true",
        help="tune each family (or unpaired file) on its own, instead of all together",
    )
    tu.add_argument(
        "--tolerance",
        type=float,
        default=0.05,
        metavar="FRACTION",
        help="stop when the next looser value tried is within this fraction (default 0.05)",
    )
    tu.add_argument(
        "--scan",
        type=int,
        default=5,
        metavar="N",
        help="values of the first scan over the metric's range, both ends included (default 5)",
    )
    tu.add_argument(
        "--reference",
        action="append",
        metavar="NAME=VALUE",
        help="also try this limit and report it beside the tuned one (e.g. risk=0.01)",
    )
    _engine_args(tu)
    tu.add_argument("--max-time", type=_positive_float, metavar="SECONDS")
    tu.add_argument("--keep-overlapping", action="store_true", help=keep_help)
    tu.add_argument("--json", metavar="PATH", help="write the tuned limits and every value tried")
    tu.add_argument("--plot", metavar="PATH.svg", help="write the time lost vs limit as SVG")
    tu.add_argument("--scenario-dir", metavar="DIR", help=argparse.SUPPRESS)

    v = sub.add_parser("serve", help="open the browser inspector")
    v.add_argument("scenario", nargs="?", default="left-turn-cyclist", metavar="SCENARIO")
    v.add_argument("--scenario-dir", metavar="DIR", help="also offer the XML files of DIR")
    v.add_argument("--host", default="127.0.0.1")
    v.add_argument("--port", type=_port, default=8080)

    b = sub.add_parser("bench", help="measure every stage against the paper's figures")
    b.add_argument("--quick", action="store_true", help="a short run (well under a minute)")
    b.add_argument("--json", metavar="PATH")
    b.add_argument("--corpus", metavar="DIR", help="also the median step over DIR's *.xml files")

    g = sub.add_parser("generate", help="regenerate the bundled scenario files")
    g.add_argument("--out", metavar="DIR", help="output folder (default: the package's)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Every failure ends as one line on stderr: user errors exit 2, Ctrl-C 130, a bug 1
    (OCCLUSCOPE_DEBUG=1 shows its traceback)."""
    from occluscope.core import allocator

    from .common import UserError, fail, install_interrupt_handler, interrupt_heard

    try:
        args = parser().parse_args(argv)
        install_interrupt_handler()
        allocator.tune()
        if args.command in ("run", "sweep", "serve"):  # they evaluate metrics soon
            from occluscope.core.metrics import _jit

            _jit.warm_up_in_background(("commonroad.common.file_reader",))
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        warnings.showwarning = _one_line_warning
        return _dispatch(args)
    except UserError as e:
        return fail(str(e))
    except KeyboardInterrupt:
        interrupt_heard()
        return fail("interrupted", 130)
    except BrokenPipeError:
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the exit flush
        return 1
    except Exception as e:  # noqa: BLE001 - never a traceback unless asked for
        if os.environ.get("OCCLUSCOPE_DEBUG"):
            raise
        msg = " ".join(str(e).split())[:300]
        return fail(
            f"internal error: {type(e).__name__}: {msg} (set OCCLUSCOPE_DEBUG=1 for details)", 1
        )


def _dispatch(args) -> int:
    if args.command == "scenarios":
        from occluscope import scenarios

        for name, text in scenarios.BUNDLED.items():
            mark = "" if scenarios.path_of(name).is_file() else "  (file missing)"
            print(f"{name:30} {text}{mark}")
        return 0
    if args.command == "metrics":
        from .common import metric_table

        print(metric_table())
        return 0
    if args.command == "run":
        from .runs import cmd_run

        return cmd_run(args)
    if args.command == "sweep":
        from .runs import cmd_sweep

        return cmd_sweep(args)
    if args.command == "tune":
        from .tune import cmd_tune

        return cmd_tune(args)
    if args.command == "serve":
        from .inspector import cmd_serve

        return cmd_serve(args)
    if args.command == "bench":
        from .bench import cmd_bench

        return cmd_bench(args)
    if args.command == "generate":
        from occluscope.scenarios.generate import main as gen

        return gen(["--out", args.out] if args.out else [])
    return 2


if __name__ == "__main__":
    sys.exit(main())
