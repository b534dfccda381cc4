"""What the argparse entry points (jaxcur-aggregate, jaxcur-figures, jaxcur-compare) share:
the parser, argument types and the error exit.

Kept free of heavy imports, so a usage error is reported at once.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from jaxcur.io.files import WriteError


def argument_parser(prog: str, doc: str | None) -> argparse.ArgumentParser:
    """The entry point's parser: named `prog` (its console script, as in usage lines and the
    provenance it records) and described by the first line of its module docstring `doc`."""
    return argparse.ArgumentParser(prog=prog, description=(doc or "").splitlines()[0])


def fail(message: str) -> int:
    """Prints `error: message` to stderr; returns the exit code 2 (bad input, nothing done)."""
    print(f"error: {message}", file=sys.stderr)
    return 2


def reports_write_errors(main: Callable[..., int]) -> Callable[..., int]:
    """Wraps an argparse main: a full disk or a permission error is the error exit (2),
    naming the file and what to do (`jaxcur.io.files.WriteError`), not a traceback."""

    @functools.wraps(main)
    def wrapped(argv: list[str] | None = None) -> int:
        try:
            return main(argv)
        except WriteError as error:
            return fail(str(error))

    return wrapped


def require_dirs(paths: Iterable[Path]) -> int:
    """0 if every path is a directory; else the error exit (2), naming the first that is not."""
    for path in paths:
        if not Path(path).is_dir():
            return fail(f"{path} does not exist or is not a directory")
    return 0


def add_strict(parser: argparse.ArgumentParser) -> None:
    """The --strict flag of the readers that set runs side by side (aggregate, compare)."""
    parser.add_argument(
        "--strict",
        action="store_true",
        help="refuse (exit 2, nothing written) runs of different code (commit, dirty flag or "
        "random stream, as their markers record it) instead of warning",
    )


def check_code(markers: Mapping[str, Mapping[str, Any]], strict: bool) -> int:
    """0, after a warning on stderr where the runs (name -> marker) ran different code
    (`jaxcur.analysis.runs.mixed_code`); with `strict`, the error exit (2) instead."""
    from jaxcur.analysis.runs import mixed_code

    message = mixed_code(markers)
    if message is None:
        return 0
    if strict:
        return fail(f"{message}; refused (--strict)")
    print(f"warning: {message} (--strict refuses them)", file=sys.stderr)
    return 0


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1, or a message naming the bad value."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: expected an integer >= 1")
    return value


HELP_FLAGS = ("--help", "-h")


def answer_help(config_name: str, app_name: str) -> None:
    """Prints the help of the Hydra app `app_name` and exits 0 if argv asks for it (--help
    or -h); returns otherwise.

    For the apps whose help template shows only their config (configs/hydra/help/engine.yaml:
    fig5, sweep, bench, perception_eval): the same text as Hydra's `--help`, composed with
    Hydra's compose API (the other arguments are overrides, as there). Hydra's own `--help`
    first lists every config group of every installed plugin, which takes seconds, for a
    template that shows none of them.
    """
    args = sys.argv[1:]
    if not any(arg in HELP_FLAGS for arg in args):
        return
    import string

    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf, open_dict

    overrides = [arg for arg in args if arg not in HELP_FLAGS]
    with initialize_config_module(version_base="1.3", config_module="jaxcur.configs"):
        cfg = compose(config_name, overrides=overrides, return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.job.name = app_name
    template = cfg.hydra.help.template
    job = OmegaConf.masked_copy(cfg, [str(key) for key in cfg if key != "hydra"])
    print(string.Template(template).substitute(CONFIG=OmegaConf.to_yaml(job, resolve=False)))
    sys.exit(0)
