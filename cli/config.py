"""``hopperhet config``: every configuration key with its default, unit, allowed range and
whether the default is the paper's, assumed, or a choice of the method."""
from __future__ import annotations

from typing import List

import typer


def config(
    keys: List[str] = typer.Argument(None, help="Keys to show (all when none): hopper.width, run ...; a section "
                                               "name shows its keys.", show_default=False),
    toml: bool = typer.Option(False, "--toml", help="Print the default configuration as TOML instead (a file to "
                                                   "edit and pass to --config)."),
) -> None:
    """List the configuration keys (for --set KEY=VALUE and --config files)."""
    from hopperhet.config import SimulationConfig, parameters

    if toml:
        typer.echo(SimulationConfig().to_toml(), nl=False)
        return
    rows = parameters()
    if keys:
        chosen = [p for p in rows if any(p.key == k or p.key.startswith(k.rstrip(".") + ".") for k in keys)]
        unknown = [k for k in keys if not any(p.key == k or p.key.startswith(k.rstrip(".") + ".") for p in rows)]
        if unknown:
            typer.echo(f"Error: unknown key(s) {', '.join(unknown)}: expected one of {', '.join(p.key for p in rows)} "
                       "or a section name", err=True)
            raise typer.Exit(2)
        rows = chosen
    head = ("key", "default", "unit", "allowed", "default is")
    table = [head] + [(p.key, _text(p.default), p.unit, p.allowed, p.source) for p in rows]
    width = [max(len(r[i]) for r in table) for i in range(len(head))]
    for r in table:
        typer.echo("  ".join(c.ljust(w) for c, w in zip(r, width)).rstrip())
    notes = [p for p in rows if p.note]
    if notes:
        typer.echo("\nAssumed (the paper leaves these open):")
        for p in notes:
            typer.echo(f"  {p.key}: {p.note}")
    typer.echo("\nUnits: d_s = m_s = g = 1 (MODEL.md); time in sqrt(d_s/g); d_max = the larger diameter.")


def _text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return f"{value:g}" if isinstance(value, float) else str(value)
