"""The ``wncs`` console script: the root group, command discovery and clean error reporting."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import click

from wncs_design import __version__
from wncs_design.errors import WncsError


def _show_versions(ctx: click.Context, _param: click.Parameter, value: bool) -> None:
    if not value or ctx.resilient_parsing:
        return
    from .versions import format_versions, versions

    click.echo(format_versions(versions()))
    ctx.exit()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="wncs")
@click.option("--show-versions", is_flag=True, is_eager=True, expose_value=False,
              callback=_show_versions,
              help="Show the versions of Python, wncs and its dependencies, the SDP solvers "
                   "installed, casadi's IPOPT, and whether the compiled GRU rollout runs; exit.")
@click.option("--debug", is_flag=True, help="Show full tracebacks instead of one-line errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """wncs: design and verification of wireless networked control systems.

    Pipeline (`wncs run`): identify -> synth (= synth-lmi, tune-g, Kalman K) -> analyze ->
    simulate -> report -> check.
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


#: words whose "." does not end a sentence (click's own summary would stop at "eq." or "Fig.")
ABBREVIATIONS = ("eq", "eqs", "fig", "figs", "sec", "e.g", "i.e", "cf", "vs", "approx", "no", "ref")


#: a first sentence longer than this is cut at its first ":" or ";" (outside parentheses)
SUMMARY_CHARS = 100


def summary(text: str | None) -> str:
    """The first sentence of a command's help (its first paragraph), for ``wncs --help``: a
    "." after an abbreviation ("eq.", "Fig.", "e.g.") or inside parentheses ends nothing; a
    sentence over ``SUMMARY_CHARS`` is cut after its first clause instead."""
    para = " ".join((text or "").strip().split("\n\n")[0].split())
    depth, clause = 0, None
    for i, ch in enumerate(para):
        depth += (ch in "([") - (ch in ")]")
        end = i + 1 == len(para) or para[i + 1] == " "
        if ch in ":;" and depth <= 0 and end and clause is None and i >= 20:
            clause = para[:i] + "."
        if ch == "." and depth <= 0 and end and para[i - 1] != ".":  # "TRACE..." goes on
            word = para[:i].rsplit(" ", 1)[-1].lstrip("(").lower()
            if word not in ABBREVIATIONS:
                para = para[:i + 1]
                break
    # a long sentence: its first clause (up to ":" or ";"), so the command table stays short
    return clause if clause is not None and len(para) > SUMMARY_CHARS else para


def _set_summaries(cmd: click.Command) -> None:
    """Give every command without a short_help the full first sentence of its help."""
    if cmd.short_help is None and cmd.help:
        cmd.short_help = summary(cmd.help)
    for sub in getattr(cmd, "commands", {}).values():
        _set_summaries(sub)


def _register() -> None:
    import wncs_cli

    for mod in sorted(pkgutil.iter_modules(wncs_cli.__path__), key=lambda m: m.name):
        if mod.name in {"main", "options", "versions"} or mod.name.startswith("_"):
            continue
        module = importlib.import_module(f"wncs_cli.{mod.name}")
        for command in getattr(module, "COMMANDS", []):
            _set_summaries(command)
            cli.add_command(command)


_register()


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; turn library errors into ``error: ...`` lines and exit statuses."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        rv = cli.main(args=args, prog_name="wncs", standalone_mode=False)
    except click.exceptions.Exit as e:
        sys.exit(e.exit_code)
    except click.ClickException as e:
        e.show()
        sys.exit(e.exit_code)
    except click.exceptions.Abort:
        click.echo("Aborted!", err=True)
        sys.exit(1)
    except WncsError as e:
        if debug:
            raise
        click.echo(f"error: {e}", err=True)
        sys.exit(e.exit_code)
    except FileNotFoundError as e:
        if debug:
            raise
        click.echo(f"error: {e.filename}: no such file", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
