"""Options shared by the commands, defined once (as rasterio's ``rio`` does in rio/options.py),
and the JSON printer. Choices and defaults come from library constants; each factory takes the
command's own help text (and default, where commands differ) so the wording stays specific.

Only light modules are imported here: ``wncs --help`` imports every command module.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import click

from wncs_design._util.jsonio import jsonable
from wncs_design.lmi.criteria import CRITERIA
from wncs_design.pipeline.stages import DEFAULT_SEED

Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]


def echo_json(obj: Any) -> None:
    """Print ``obj`` as JSON on stdout (numpy values as plain numbers, non-finite as null)."""
    click.echo(json.dumps(jsonable(obj), indent=2))


def json_option(help: str = "Print the result as JSON.") -> Decorator:
    """``--json`` (parameter ``as_json``)."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def output_option(help: str, *, required: bool = True, dest: str = "output",
                  folder: bool = False, metavar: str | None = None) -> Decorator:
    """``-o/--output`` FILE (or FOLDER)."""
    kind = click.Path(file_okay=False) if folder else click.Path(dir_okay=False)
    return click.option("-o", "--output", dest, required=required, default=None, type=kind,
                        metavar=metavar, help=help)


def duration_option(help: str, default: float | None = None, required: bool = False
                    ) -> Decorator:
    """``--duration`` SECONDS."""
    return click.option("--duration", type=float, default=default, required=required,
                        show_default=default is not None, help=help)


def seed_option(default: int | None = DEFAULT_SEED, help: str | None = None) -> Decorator:
    """``--seed`` (default: the pipeline's seed, or None meaning the spec's)."""
    return click.option("--seed", type=int, default=default, show_default=default is not None,
                        help=help)


def h_option(default: float | None = None, help: str = "Control period [s].") -> Decorator:
    """``--h`` PERIOD [s]."""
    return click.option("--h", "h", type=float, default=default,
                        show_default=default is not None, help=help)


def _upper(_ctx: click.Context, _param: click.Parameter, value: tuple[str, ...]
           ) -> tuple[str, ...] | None:
    return tuple(v.upper() for v in value) or None


def solver_option(help: str = "SDP solver(s), in order (default: {default})."
                  ) -> Decorator:
    """``--solver`` NAME, repeatable (parameter ``solvers``: upper-case names, None when not
    given: the library's ``lmi.solvers.DEFAULT_SOLVERS``, which ``{default}`` in ``help``
    names)."""
    from wncs_design.lmi.solvers import describe

    return click.option("--solver", "solvers", multiple=True, callback=_upper, metavar="NAME",
                        help=help.format(default=describe()))


def criterion_option(help: str, multiple: bool = False, dest: str = "criterion") -> Decorator:
    """``--criterion`` among the library's LMI criteria (``lmi.criteria.CRITERIA``)."""
    return click.option("--criterion", dest, multiple=multiple, default=None,
                        type=click.Choice(CRITERIA), help=help)


def scheduler_option(help: str = "Dask scheduler address (tcp://host:8786); default: local "
                     "process pool.") -> Decorator:
    """``--scheduler`` ADDR."""
    return click.option("--scheduler", default=None, metavar="ADDR", help=help)


def workers_option(help: str = "Local pool size (default: CPUs).") -> Decorator:
    """``--workers`` N."""
    return click.option("--workers", type=int, default=None, help=help)


def progress_option(help: str = "Progress bar on stderr (default: when stderr is a terminal)."
                    ) -> Decorator:
    """``--progress/--no-progress`` (None: when stderr is a terminal)."""
    return click.option("--progress/--no-progress", default=None, help=help)


def quiet_option(help: str = "No progress on stderr.") -> Decorator:
    """``--quiet``."""
    return click.option("--quiet", is_flag=True, help=help)


def key_options(who: str) -> Decorator:
    """``--key-file`` / ``--key-env`` (parameters ``key_file``, ``key_env``): the shared key of
    authenticated packets (``runtime.auth``); never the key itself on the command line."""
    def deco(f: Callable[..., Any]) -> Callable[..., Any]:
        f = click.option("--key-env", "key_env", default=None, metavar="NAME",
                         help=f"Authenticate {who} with the key in environment variable NAME.")(f)
        return click.option("--key-file", "key_file", type=click.Path(dir_okay=False),
                            default=None, help=f"Authenticate {who} with the key in this file "
                            "(at least 16 bytes; HMAC-SHA256 tag and sequence numbers).")(f)
    return deco


def load_key_opt(key_file: str | None, key_env: str | None) -> bytes | None:
    """The key named by ``--key-file``/``--key-env``, None when neither is given."""
    if key_file is None and key_env is None:
        return None
    from wncs_design.runtime.auth import load_key

    return load_key(key_file, key_env)
