"""``aiml example ...``: how a plugin adds its own sub-commands to the aiml CLI (entry point ``aiml.commands``)."""

from __future__ import annotations

from typing import Annotated

import numpy as np
import typer

app = typer.Typer(help="Commands of the example plugin.", no_args_is_help=True, add_completion=False)


@app.command()
def apply(
    u: Annotated[str, typer.Argument(help="four comma-separated commands in [0, 1]")],
    gain: Annotated[float, typer.Option(help="output gain g of the mixer (m)")] = 0.1,
) -> None:
    """Apply one command to the example mixer plant and print the outcome."""
    from aiml.protocols import PluginContext
    from aiml_example.mixer import MixerPlant

    plant = MixerPlant(MixerPlant.Config(gain=gain), PluginContext(rng=np.random.default_rng(0)))
    outcome = plant.apply(np.array([float(v) for v in u.split(",")]))
    print(" ".join(f"{v:.6f}" for v in outcome.x))


@app.command()
def info() -> None:
    """Say what this plugin provides."""
    print("aiml-example-plugin: plant example-mixer")
