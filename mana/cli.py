"""The ``mana`` command line.

Imports of the engine are deferred to the command that needs them, so ``mana --help`` and
a one-off ``mana analogize`` start quickly.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from . import __version__


class UsageError(Exception):
    """A user error: reported as one line, exit status 1, no traceback."""


def _range(text: str) -> tuple[int | None, int | None]:
    """Parse ``S:E`` (end exclusive; either side may be empty)."""
    start, sep, end = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"range {text!r} is not START:END")
    try:
        return (int(start) if start else None, int(end) if end else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"range {text!r} is not START:END with whole frame numbers") from None


def _weights(text: str) -> tuple[float, float]:
    # Only the form is checked here; the values' range is the engine's (AnalogyConfig).
    try:
        wa, wb = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"weights {text!r} are not WA,WB (two numbers)") from None
    return wa, wb


def whole_number(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: a whole number in [lo, hi] (counts of workers, batch sizes …)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{value} is outside [{lo}, {hi}]")
        return value

    parse.__name__ = "whole number"  # argparse names the type in its messages
    return parse


CATALOG_ENV = "MANA_CATALOG"


def catalog_option(p: argparse.ArgumentParser, required: bool = True, positional: bool = False) -> None:
    """``--catalog/-c CAT``, the one spelling of a command's catalog; ``$MANA_CATALOG`` when not
    given. ``required``: without either, a one-line usage error. ``positional``: also accept the
    old ``mana init CAT`` form (deprecated)."""
    p.add_argument(
        "--catalog",
        "-c",
        metavar="CAT",
        type=Path,
        help=f"catalog directory (default: ${CATALOG_ENV})",
    )
    if positional:
        p.add_argument("catalog_positional", metavar="CAT", nargs="?", type=Path, help="deprecated: use --catalog")
    p.set_defaults(catalog_parser=p, catalog_required=required)


def _resolve_catalog(args: argparse.Namespace) -> None:
    """Fill ``args.catalog`` from the old positional form or ``$MANA_CATALOG``."""
    parser = getattr(args, "catalog_parser", None)
    if parser is None:
        return
    old = getattr(args, "catalog_positional", None)
    if old is not None:
        if args.catalog is not None and args.catalog != old:
            parser.error(f"two catalogs given: {old} and --catalog {args.catalog}")
        note = f"give the catalog as --catalog {old} (CAT alone is deprecated)"
        print(f"mana {args.command}: note: {note}", file=sys.stderr)
        args.catalog = old
    if args.catalog is None and os.environ.get(CATALOG_ENV):
        args.catalog = Path(os.environ[CATALOG_ENV])
    if args.catalog is None and args.catalog_required:
        parser.error(f"no catalog: give --catalog CAT or set {CATALOG_ENV}")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the CLI's rule for every user error)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


# Which option sets each AnalogyConfig field, for naming it in an error.
_FLAG_OF = {"w_a": "--weights", "w_b": "--weights", "mu": "--prior", "root_mode": "--root-frame"}


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="mana", description="Motion analogies: A : A' :: B : B'.")
    p.add_argument("--version", action="version", version=f"mana {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    an = sub.add_parser(
        "analogize",
        help="make B' from B as A' is made from A (one-off, BVH files in and out)",
        description="Learn what changes from A to A' (poses, timing, path) and apply it to B, "
        "writing B' on B's skeleton.",
    )
    an.add_argument("a", metavar="A.bvh", type=Path)
    an.add_argument("a_prime", metavar="A_PRIME.bvh", type=Path)
    an.add_argument("b", metavar="B.bvh", type=Path)
    an.add_argument("-o", "--output", metavar="OUT.bvh", type=Path, required=True)
    an.add_argument(
        "--pair",
        nargs=2,
        action="append",
        default=[],
        metavar=("A2.bvh", "A2_PRIME.bvh"),
        type=Path,
        help="another example pair (another take); repeatable, fitted together with A, A'",
    )
    an.add_argument(
        "--align",
        default="auto",
        metavar="auto|JOINT.CHANNEL",
        help="align on z-normalised joint positions (auto, default) or on one channel, e.g. Hips.Xrotation",
    )
    an.add_argument("--range-a", type=_range, metavar="S:E", help="use frames S..E-1 of A")
    an.add_argument("--range-a-prime", type=_range, metavar="S:E", help="use frames S..E-1 of A'")
    an.add_argument("--range-b", type=_range, metavar="S:E", help="use frames S..E-1 of B")
    an.add_argument("--weights", type=_weights, metavar="WA,WB", help="smoothness weights of a(t) and b(t)")
    an.add_argument("--prior", type=float, metavar="MU", help="pull of a(t) toward 1 (NOTES 4)")
    an.add_argument(
        "--root",
        choices=("transfer", "keep", "auto"),
        help="transfer the root path from the examples, keep B's path, or transfer it only when B travels"
        " (auto; default: AnalogyConfig's)",
    )
    an.add_argument(
        "--root-frame",
        choices=("local", "world"),
        default="local",
        help="root DOFs in the character's own frame (default) or the paper's world deltas",
    )
    an.add_argument("--model", choices=("full", "offset"), default="full", help="a(t)·x+b(t) or a constant offset")
    an.add_argument(
        "--cycles",
        choices=("off", "auto"),
        default="off",
        help="auto: align locomotion foot strike to foot strike against every cycle of A (else DTW)",
    )
    an.add_argument(
        "--shrink", type=float, metavar="S", help="pull the full model toward the offset, 0..1 (default: the engine's)"
    )
    an.add_argument(
        "--retime", action=argparse.BooleanOptionalAction, help="§3.6: give B' its own timing (--no-retime: B's)"
    )
    an.add_argument(
        "--cleanup",
        action=argparse.BooleanOptionalAction,
        help="§3.7 footskate cleanup (--no-cleanup skips it; foot sliding is still reported)",
    )
    an.add_argument(
        "--feet",
        action="append",
        metavar="ANKLE[,TOE]",
        help="a leg's foot joints, for skeletons whose names are not recognised (repeat per leg)",
    )
    an.add_argument("--report", metavar="REPORT.json", type=Path, help="write diagnostics as JSON")
    an.add_argument("--format", choices=("text", "json"), default="text", help="what to print")
    an.set_defaults(func=_analogize)

    from . import catalog_commands, pipeline_commands, viz_commands

    catalog_commands.add_commands(sub)
    pipeline_commands.add_commands(sub)
    viz_commands.add_commands(sub)
    return p


def _read(path: Path):
    from engine.bvh import read_bvh

    if not path.exists():  # a FIFO or a device exists, and read_bvh says what it is
        raise UsageError(f"{path}: no such file")
    return read_bvh(path)


def engine_config(**fields):
    """An AnalogyConfig from command-line values; a value out of range is a UsageError naming
    its option (the engine checks the ranges, once, for the CLI and recipes alike)."""
    from engine.analogy import AnalogyConfig, ConfigError

    try:
        return AnalogyConfig(**fields)
    except ConfigError as e:
        flag = _FLAG_OF.get(e.field, "--" + e.field.replace("_", "-"))
        raise UsageError(f"{flag}: {e}") from None


def _own_slide(value: float | None) -> str:
    """An own-contact sliding value, or why there is none (no contacts detected on B')."""
    return "not measured (no contacts)" if value is None else f"{value:.3f} cm per contact frame"


def _analogize(args: argparse.Namespace) -> int:
    from engine.analogy import analogize
    from engine.bvh import write_bvh
    from engine.model import Weights

    w = Weights()
    if args.weights:
        w = Weights(w_a=args.weights[0], w_b=args.weights[1], mu=w.mu)
    if args.prior is not None:
        w = Weights(w_a=w.w_a, w_b=w.w_b, mu=args.prior)
    given = {"root": args.root, "shrink": args.shrink, "retime": args.retime, "cleanup": args.cleanup}
    config = engine_config(
        align=args.align,
        weights=w,
        root_mode=args.root_frame,
        model=args.model,
        cycles=args.cycles,
        **{k: v for k, v in given.items() if v is not None},
        feet=None if not args.feet else tuple(tuple(n.strip() for n in leg.split(",")) for leg in args.feet),
    )
    a = [_read(args.a)] + [_read(p) for p, _ in args.pair]
    ap = [_read(args.a_prime)] + [_read(q) for _, q in args.pair]
    b = _read(args.b)
    n_pairs = len(a)
    result = analogize(
        a,
        ap,
        b,
        config,
        range_a=[args.range_a] + [None] * (n_pairs - 1),
        range_a_prime=[args.range_a_prime] + [None] * (n_pairs - 1),
        range_b=args.range_b,
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    write_bvh(result.motion, args.output)
    d = result.diagnostics
    report = {
        "output": str(args.output),
        "inputs": {
            "a": [str(args.a)] + [str(p) for p, _ in args.pair],
            "a_prime": [str(args.a_prime)] + [str(q) for _, q in args.pair],
            "b": str(args.b),
        },
        "config": {
            "align": config.align,
            "weights": {"w_a": w.w_a, "w_b": w.w_b, "mu": w.mu},
            "root": config.root,
            "root_used": d.root,
            "root_frame": config.root_mode,
            "model": config.model,
            "shrink": config.shrink,
            "retime": config.retime,
            "cycles": config.cycles,
            "cleanup": config.cleanup,
            "feet": [list(leg) for leg in config.feet] if config.feet else None,
        },
        "frames": {"b": b.n_frames if args.range_b is None else d.frames["b"], "b_prime": result.motion.n_frames},
        "verdict": d.verdict,
        "diagnostics": d.to_dict(),
    }
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(report, indent=2) + "\n")
    if args.format == "json":
        print(json.dumps(report, indent=2))
        return 0
    print(f"A  : {', '.join(report['inputs']['a'])}")
    print(f"A' : {', '.join(report['inputs']['a_prime'])}")
    print(f"B  : {args.b}  ({d.frames['b']} frames)")
    print(
        f"B' : {args.output}  ({result.motion.n_frames} frames, {result.motion.fps:.4g} fps, "
        f"length ratio {d.length_ratio:.3f})"
    )
    costs = ", ".join(f"{k} {v:.3g}" for k, v in d.alignment_costs.items())
    if d.alignment == "cycles":
        print(f"alignment: foot strike to foot strike (steps: A {d.steps['a']}, B {d.steps['b']})")
    print(f"alignment cost per frame: {costs}")
    if d.widened:
        print(f"slope limit widened for: {', '.join(f'{k} (to {d.slopes[k]})' for k in d.widened)}")
    print(f"fit residual (normalised RMS): {d.fit_residual:.4f}")
    for ps in d.pair_scores:
        state = "EXCLUDED" if ps["excluded"] else "fitted"
        print(
            f"pair {ps['pair']}: {state}; A/A' {ps['frames_a']}/{ps['frames_a_prime']} frames "
            f"(length ratio {ps['length_ratio']:.2f}), A'->A cost per frame {ps['align_cost']:.3g}, "
            f"fit residual alone {ps['fit_residual']:.3f}"
        )
    if d.verdict:
        print(f"verdict: {d.verdict}")
    if d.cleanup_note and not d.contacts:
        print(f"footskate: {d.cleanup_note}")
    else:
        # "cm" are the skeleton's units: centimetres in the Bandai files, ~5.64 cm in CMU's.
        done = "before -> after cleanup" if config.cleanup else "no cleanup (--no-cleanup)"
        print(
            f"foot slide, {d.contacts} contacts ({done}; cm = skeleton units): "
            f"{d.foot_slide_before:.3f} -> {d.foot_slide_after:.3f} cm per contact frame, "
            f"total {d.foot_slide_total_before:.1f} -> {d.foot_slide_total_after:.1f} cm; "
            f"deepest below the floor {d.penetration_before:.2f} -> {d.penetration_after:.2f} cm"
        )
        print(
            f"foot slide on B''s own contacts ({d.contacts_own} found on the final B' by height and speed): "
            f"{_own_slide(d.foot_slide_own_before)} -> {_own_slide(d.foot_slide_own_after)}"
        )
        if config.cleanup:
            print(
                f"cleanup changed joints by up to {d.cleanup_max_joint_change:.1f} deg, "
                f"the root height by up to {d.cleanup_max_root_shift:.2f} cm"
            )
    print("time per stage: " + ", ".join(f"{k} {v:.1f} ms" for k, v in d.stage_ms.items()))
    if args.report:
        print(f"report: {args.report}")
    return 0


def _user_errors() -> tuple[type[Exception], ...]:
    """The engine's errors that describe bad input in one line naming the file or clip."""
    from engine.align import AlignmentError
    from engine.analogy import AnalogyError
    from engine.bvh import BvhError
    from engine.motion import SkeletonMismatch

    errors: tuple[type[Exception], ...] = (AlignmentError, AnalogyError, BvhError, SkeletonMismatch)
    if "catalog" in sys.modules:
        from catalog import CatalogError

        errors += (CatalogError,)
    return errors


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    _resolve_catalog(args)
    try:
        status = args.func(args)
        sys.stdout.flush()  # a reader that went away is found here, not at exit
        return status
    except BrokenPipeError:
        # The reader stopped early (`mana query … | head`): end quietly as CLI tools do. Python
        # would report the pipe again when it flushes stdout at exit, so stdout goes to
        # /dev/null (Python's docs, signal module, "Note on SIGPIPE").
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except UsageError as e:
        print(f"mana {args.command}: error: {e}", file=sys.stderr)
        return 1
    except Exception as e:
        if not isinstance(e, (OSError, *_user_errors())):
            raise
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"mana {args.command}: error: {msg}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    # Run as `python -m mana.cli`, this file is `__main__`, a second copy of the module: the
    # commands raise `mana.cli.UsageError`, so `mana.cli`'s main must be the one that catches it.
    from mana.cli import main as _main

    sys.exit(_main())
