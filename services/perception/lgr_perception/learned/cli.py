"""`lgr perception train`: the command around `lgr_perception.learned.training.train` (see that
module for the loss, the augmentation, the checkpoints and `--resume`).

    lgr perception train --data DIR [--data DIR2 ...] --out FILE --epochs E --seed S [--init WEIGHTS]
                         [--widths W0 W1 W2 W3] [--decoder-width WD] [--context]
                         [--resume] [--batch 16] [--lr 3e-3]

A progress bar and the epoch records on stderr; the training record (without its history) as one
JSON line on stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

import torch

from lgr_perception.learned.model import Architecture
from lgr_perception.learned.training import train


def _progress(step: int, total: int, loss: float, started: float, epoch: int) -> None:
    done = step / max(total, 1)
    elapsed = time.perf_counter() - started
    eta = elapsed / max(done, 1e-9) * (1 - done) if done else float("nan")
    bar = "#" * int(30 * done) + "-" * (30 - int(30 * done))
    print(f"\r[{bar}] {step}/{total} epoch {epoch} loss {loss:.3f} {elapsed:.0f}s eta {eta:.0f}s",
          end="", file=sys.stderr, flush=True)


def _architecture(args: argparse.Namespace) -> Architecture | None:
    """The network `--widths`, `--decoder-width` and `--context` ask for; None: the default
    (or, with `--init`, that file's)."""
    sized = args.widths is not None or args.decoder_width is not None
    if args.init is None:
        if not (args.context or sized):
            return None
        base = Architecture()
    else:
        try:
            state = torch.load(args.init, map_location="cpu", weights_only=True)
            base = Architecture.from_dict(state["architecture"])
        except (KeyError, RuntimeError, TypeError, AttributeError, ValueError) as exc:
            raise ValueError(f"--init {args.init}: not a weights file of this command ({exc})") from exc
        if sized and (tuple(args.widths or base.widths) != base.widths
                      or (args.decoder_width or base.decoder_width) != base.decoder_width):
            raise ValueError(f"--init {args.init}: its network has widths {list(base.widths)} and decoder "
                             f"width {base.decoder_width}; --widths/--decoder-width cannot change them")
        if not args.context:
            return None
    return dataclasses.replace(base, widths=tuple(args.widths or base.widths),
                               decoder_width=args.decoder_width or base.decoder_width,
                               context=args.context or base.context)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lgr perception train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, action="append", required=True,
                        help="a directory of `lgr perception dataset` (repeatable: pooled)")
    parser.add_argument("--init", type=Path, default=None,
                        help="start from these weights (a file of this command) instead of a random network")
    parser.add_argument("--out", type=Path, required=True, help="the weights file to write")
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--validation", nargs="*", default=None, help="house ids held out (default: the last two)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (default 1: on the shared 2-core machine 2 threads ran 2.5x slower)")
    parser.add_argument("--checkpoint-every", type=int, default=100, help="steps between checkpoints")
    parser.add_argument("--context", action="store_true",
                        help="add the global context branch (model.py) to the network (with --init: to its network)")
    parser.add_argument("--widths", type=int, nargs=4, default=None, metavar="W",
                        help="the encoder's channels at its 4 levels (default 16 32 64 128; recorded in the weights file)")
    parser.add_argument("--decoder-width", type=int, default=None, help="the decoder's channels (default 24)")
    parser.add_argument("--resume", action="store_true", help="continue from FILE.ckpt")
    parser.add_argument("--max-steps", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.epochs < 1 or args.batch < 1 or args.seed < 0 or args.threads < 1 or not args.lr > 0:
        parser.error("--epochs, --batch and --threads must be >= 1, --seed >= 0, --lr > 0")
    for data in args.data:
        if not (data / "manifest.json").is_file():
            parser.error(f"--data {data}: no manifest.json (make one with `lgr perception dataset`)")
    if args.init is not None and not args.init.is_file():
        parser.error(f"--init {args.init}: no such file")
    if (args.widths is not None and min(args.widths) < 1) or (args.decoder_width is not None and args.decoder_width < 1):
        parser.error("--widths and --decoder-width must be >= 1")
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="\n%(message)s")
    try:
        arch = _architecture(args)
        record = train(args.data, args.out, args.epochs, args.seed, args.batch, args.lr, args.validation,
                       args.resume, args.checkpoint_every, args.threads, max_steps=args.max_steps,
                       progress=_progress, init=args.init, arch=arch)
    except ValueError as exc:
        print(f"lgr perception train: {exc}", file=sys.stderr)
        return 1
    finally:
        print(file=sys.stderr)  # ends the progress bar's line
    print(json.dumps({k: v for k, v in record.items() if k != "history"} | {"last": record["history"][-1:]}))
    return 0
