"""The ``mana`` command line.

Imports of the engine are deferred to the command that needs them, so ``mana --help`` and
a one-off ``mana analogize`` start quickly.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NoReturn

from engine.errors import EngineError

from . import __version__, catalog_commands, jsonout, pipeline_commands, similar_commands, tag_commands, viz_commands
from .engine_options import add_engine_options, engine_config, engine_settings
from .errors import UsageError
from .options import CATALOG_ENV, catalog_option, whole_number

__all__ = ["CATALOG_ENV", "catalog_option", "main", "whole_number"]


def _range(text: str) -> tuple[int | None, int | None]:
    """Parse ``S:E`` (end exclusive; either side may be empty)."""
    start, sep, end = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"range {text!r} is not START:END")
    try:
        return (int(start) if start else None, int(end) if end else None)
    except ValueError:
        raise argparse.ArgumentTypeError(f"range {text!r} is not START:END with whole frame numbers") from None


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
    an.add_argument("--range-a", type=_range, metavar="S:E", help="use frames S..E-1 of A")
    an.add_argument("--range-a-prime", type=_range, metavar="S:E", help="use frames S..E-1 of A'")
    an.add_argument("--range-b", type=_range, metavar="S:E", help="use frames S..E-1 of B")
    add_engine_options(an)
    an.add_argument("--report", metavar="REPORT.json", type=Path, help="write diagnostics as JSON")
    an.add_argument("--format", choices=("text", "json"), default="text", help="what to print")
    an.set_defaults(func=_analogize)

    catalog_commands.add_commands(sub)
    similar_commands.add_commands(sub)
    tag_commands.add_commands(sub)
    pipeline_commands.add_commands(sub)
    viz_commands.add_commands(sub)
    return p


def _read(path: Path):
    from engine.bvh import read_bvh

    if not path.exists():  # a FIFO or a device exists, and read_bvh says what it is
        raise UsageError(f"{path}: no such file")
    return read_bvh(path)


# The settings `mana analogize --format json` shows in its own layout; the others follow by name.
_SHOWN = {"align", "w_a", "w_b", "mu", "root", "root_mode", "model", "shrink", "retime", "cycles", "cleanup", "feet"}


def _own_slide(value: float | None) -> str:
    """An own-contact sliding value, or why there is none (no contacts detected on B')."""
    return "not measured (no contacts)" if value is None else f"{value:.3f} cm per contact frame"


def _analogize(args: argparse.Namespace) -> int:
    from catalog.files import atomic_output, check_output
    from engine.analogy import analogize
    from engine.bvh_write import format_bvh
    from engine.params import values

    config = engine_config(engine_settings(args))
    for out in (args.output, args.report):  # refused before the work, not after it
        if out is not None:
            check_output(out)
    w = config.weights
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
    text = format_bvh(result.motion)
    with atomic_output(args.output) as f:
        f.write(text)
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
            **{k: v for k, v in values(config).items() if k not in _SHOWN},
        },
        "frames": {"b": b.n_frames if args.range_b is None else d.frames["b"], "b_prime": result.motion.n_frames},
        "verdict": d.verdict,
        "diagnostics": d.to_dict(),
    }
    if args.report:
        with atomic_output(args.report) as f:
            f.write(jsonout.dumps(report) + "\n")
    if args.format == "json":
        jsonout.emit(report)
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
        p = ps["pair"]
        state = "EXCLUDED" if ps["excluded"] else ("left out (unlike B)" if p in d.left_out else "fitted")
        weight = f", weight {d.pair_weights[p]:.2f}" if p < len(d.pair_weights) else ""
        print(
            f"pair {p}: {state}{weight}; A/A' {ps['frames_a']}/{ps['frames_a_prime']} frames "
            f"(length ratio {ps['length_ratio']:.2f}), A'->A cost per frame {ps['align_cost']:.3g}"
            + ("" if ps["fit_residual"] is None else f", fit residual alone {ps['fit_residual']:.3f}")
        )
    if d.trust:
        print("trust in the examples (1: B moves as they do): "
              + ", ".join(f"{k} {v:.2f}" for k, v in d.trust.items()))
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
    """The errors that describe bad input in one line naming the file, clip or recipe: the
    engine's and, once it is loaded, the catalog's."""
    errors: tuple[type[Exception], ...] = (EngineError,)
    if "catalog" in sys.modules:
        from catalog import CatalogError

        errors += (CatalogError,)
    return errors


def _disk_full(e: BaseException) -> str | None:
    """``disk full while writing FILE`` when ``e`` comes of a full disk (HDF5 and SQLite say
    so in errors of their own), else None."""
    if "catalog" not in sys.modules:  # nothing has written yet
        return None
    from catalog.space import disk_full_message

    return disk_full_message(e)


_status: int | None = None  # what the command returned, for ``_exit_now``


def _exit_now() -> None:
    """(At exit, last.) End the process with the command's status once every other exit
    handler ran (Prefect's last log and event flushes among them), without the interpreter's
    teardown of Prefect's, numba's and the catalog's modules (about a second here) that
    writes nothing."""
    if _status is None:  # ended by an exception: the interpreter reports it as usual
        return
    import logging

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(_status)


def main(argv: list[str] | None = None) -> int:
    global _status
    args = _parser().parse_args(argv)
    _resolve_catalog(args)
    if argv is None and args.command in ("enrich", "nightly"):
        # Registered before anything of Prefect's: exit handlers run last registered first.
        import atexit

        atexit.register(_exit_now)
    _status = _main(args)
    return _status


def _main(args: argparse.Namespace) -> int:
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
    except KeyboardInterrupt:
        # Every write to the catalog is atomic (catalog/atomic.py): a run stopped here keeps what
        # it committed, and its record says it was interrupted.
        again = ""
        if args.command in ("enrich", "nightly"):
            again = "; what was committed stays, the same command does the rest"
        print(f"mana {args.command}: interrupted{again}", file=sys.stderr)
        return 130
    except Exception as e:
        full = _disk_full(e)
        if full is None and not isinstance(e, (OSError, *_user_errors())):
            raise
        msg = full or (str(e).splitlines()[0] if str(e) else type(e).__name__)
        print(f"mana {args.command}: error: {msg}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
