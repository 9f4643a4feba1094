"""What the command modules share: the one-line error, the parser, argument types, the run
configuration flags, and loaders that turn a library error into that one line."""

from __future__ import annotations

import argparse
from pathlib import Path


EXIT_BAD_INPUT = 2


class InputError(Exception):
    """Bad input from the user; the message is printed as is."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2 (:class:`InputError`)."""

    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise InputError(message)


def non_negative_int(text: str) -> int:
    """An argument type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """An argument type: an integer >= 1."""
    value = non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("must be >= 1, got 0")
    return value


def build(cls, **fields):
    """``cls(**fields)``: a settings class, its validation error as the one-line error."""
    try:
        return cls(**fields)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def require_suffix(path: Path, suffix: str, flag: str = "--out") -> None:
    """The one-line error unless ``path`` ends in ``suffix``."""
    if path.suffix != suffix:
        raise InputError(f"{flag} {path} must end in {suffix}")


def add_config_flags(p) -> None:
    """``--config FILE`` and ``--set SECTION.KEY=VALUE`` on a run command."""
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="run settings from a TOML file, one table per section ([nmpc], "
                        "[arbiter], ...; keys: hybrid-drive config, docs/design.md)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="set one run setting, e.g. nmpc.horizon_steps=30 (after --config; "
                        "repeatable)")


def run_config(args):
    """The run's :class:`~hybrid_drive.config.RunConfig`: ``--config FILE``, then the
    perception flags of ``simulate`` (``cnn.*`` keys), then every ``--set`` in order."""
    from ..config import ConfigError, RunConfig, load_config, parse_assignment

    try:
        config = load_config(args.config) if args.config is not None else RunConfig()
        flags = {}
        for flag, key in (("weights", "cnn.weights"), ("scene_class", "cnn.scene_class"),
                          ("condition", "cnn.condition"), ("arch", "cnn.arch"),
                          ("cnn_precision", "cnn.precision")):
            value = getattr(args, flag, None)
            if value is not None:
                if args.perception != "cnn":
                    raise InputError(f"--{flag.replace('_', '-')} applies to --perception cnn "
                                     f"only")
                flags[key] = str(value)
        config = config.with_values(flags)
        return config.with_values(dict(parse_assignment(a) for a in args.set or ()))
    except ConfigError as exc:
        raise InputError(str(exc)) from None


def open_data(path: Path):
    """The data set or recording at ``path`` (:func:`hybrid_drive.dataset.open_dataset`)."""
    from ..dataset import DatasetError, open_dataset

    try:
        return open_dataset(path)
    except DatasetError as exc:
        raise InputError(str(exc)) from None


def open_perception(weights: Path | None, rig=None, precision: str = "fp32",
                    arch: str = "rows"):
    """The perception network (:func:`hybrid_drive.models.perception_cnn.load_perception`)."""
    from ..models.perception_cnn import PerceptionError, load_perception

    try:
        return load_perception(weights, rig, precision, arch)
    except PerceptionError as exc:
        raise InputError(str(exc)) from None
