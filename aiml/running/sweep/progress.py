"""The sweep's progress: one rich line per run (name, points done / budget, state) and the total.

It is fed from the client's thread only, with the events the workers send (see
:mod:`aiml.running.sweep.task`) and the outcomes of finished runs, whatever the executor.
A line is also printed when a run ends, so a log without a terminal shows every run's end. Without a
terminal (a log file, a pipe) the bars are not drawn at all, since a console of unknown width cuts them
("60… 0:…"): a line when a run starts, one when it ends and the total at the end say the same in full.
"""

from __future__ import annotations

from typing import Any

from aiml.running.sweep.task import RunOutcome, RunTask

STATE_STYLE = {
    "finished": "green",
    "resumed": "green",
    "skipped": "dim",
    "stopped": "yellow",
    "failed": "red",
}


def outcome_line(outcome: RunOutcome) -> str:
    """One line for a run's end: ``finished``, ``resumed from 12``, ``skipped (complete)``, ``failed: ...``."""
    if outcome.state == "resumed":
        what = f"resumed from {outcome.started_at}"
    elif outcome.state == "skipped":
        what = "skipped (complete)"
    elif outcome.state == "failed":
        what = f"failed: {outcome.error}"
    elif outcome.state == "stopped":
        what = "stopped (rerun the sweep to continue it)"
    else:
        what = "finished"
    return f"{outcome.name}: {outcome.n_rows}/{outcome.budget} points, {what} ({outcome.seconds:.1f} s)"


class SweepProgress:
    """A rich ``Progress`` with one task per run and one for the total; a no-op display when ``quiet``."""

    def __init__(self, console: Any, tasks: list[RunTask], start: dict[str, int], quiet: bool) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.console = console
        self.quiet = quiet
        terminal = bool(getattr(console, "is_terminal", False))
        self.live = not quiet and terminal  # draw the bars
        self.plain = not quiet and not terminal  # whole lines instead of bars
        self.progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.fields[state]}"),
            console=console,
            disable=not self.live,
            transient=False,
        )
        self.budgets = {t.name: t.budget for t in tasks}
        self.done: dict[str, int] = {t.name: min(start.get(t.name, 0), t.budget) for t in tasks}
        self.ended: set[str] = set()
        self.started: set[str] = set()
        self.ids = {
            t.name: self.progress.add_task(t.name, total=t.budget, completed=self.done[t.name], state="queued")
            for t in tasks
        }
        self.total = self.progress.add_task(
            "total", total=sum(self.budgets.values()), completed=sum(self.done.values()), state=self._total_state()
        )

    def _total_state(self) -> str:
        return f"{len(self.ended)}/{len(self.budgets)} runs ended"

    def __enter__(self) -> SweepProgress:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()
        if self.plain:
            done, total = sum(self.done.values()), sum(self.budgets.values())
            self.console.print(f"total: {done}/{total} points, {self._total_state()}", highlight=False, soft_wrap=True)

    def _set(self, name: str, n: int, state: str) -> None:
        self.done[name] = min(n, self.budgets[name])
        self.progress.update(self.ids[name], completed=self.done[name], state=state)
        self.progress.update(self.total, completed=sum(self.done.values()), state=self._total_state())

    def on_event(self, event: dict[str, Any]) -> None:
        """A worker's progress event ``{"run", "n", "budget", "state"}``; late events of ended runs are dropped."""
        name = event.get("run")
        if name not in self.ids or name in self.ended:
            return
        n = int(event.get("n", 0)) or self.done[name]
        state = str(event.get("state", ""))
        if self.plain and name not in self.started and state in ("starting", "resuming"):
            self.console.print(f"{name}: {state} at {n}/{self.budgets[name]} points", highlight=False, soft_wrap=True)
        self.started.add(name)
        self._set(name, n, state)

    def on_outcome(self, outcome: RunOutcome) -> None:
        """A run ended: its line shows the final state, and one line is printed above the display."""
        self.ended.add(outcome.name)
        style = STATE_STYLE.get(outcome.state, "")
        self._set(outcome.name, outcome.n_rows, f"[{style}]{outcome.state}[/]" if style else outcome.state)
        if not self.quiet or outcome.state == "failed":
            self.progress.console.print(outcome_line(outcome), highlight=False, soft_wrap=True)
        for warning in outcome.warnings:
            self.progress.console.print(f"[yellow]warning:[/] {outcome.name}: {warning}", highlight=False)
