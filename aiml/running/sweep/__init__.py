"""Sweeps: one spec (a base config and axes) expanded to named runs, run on a process pool or on Dask.

:mod:`~aiml.running.sweep.spec` reads and expands a spec (pure, no plugin imported);
:mod:`~aiml.running.sweep.plan` resolves every run's config, lays out the sweep folder
(``spec.toml``, ``index.json``, ``runs/<name>.h5``) and decides which runs are already done;
:mod:`~aiml.running.sweep.task` is what a worker executes for one run (create, resume or skip
it, through :mod:`aiml.running.session`); :mod:`~aiml.running.sweep.local` and
:mod:`~aiml.running.sweep.dask_executor` run tasks on a process pool or on dask.distributed;
:mod:`~aiml.running.sweep.progress` shows one line per run; :mod:`~aiml.running.sweep.runner`
joins these and is what ``aiml sweep`` calls. See ``docs/sweeps.md``.

Importing this package imports nothing heavy (no numpy, torch or dask): pool workers import it
before they set their thread limits.
"""
