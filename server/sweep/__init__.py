"""Robustness sweeps and robust gain tuning over many headless runs, on Dask.

`spec` parses `--vary KEY=SPEC`, `plan` turns the axes into variants (grid or seeded random
samples) checked against the preset, `task` is the one function a Dask worker runs per variant
(`run_preset`, as `duet run`), `cluster` opens a loopback `LocalCluster` or joins a scheduler,
`execute` streams variants through it with resume, `table` and `report` write the results, and
`tune` searches gains with Optuna over a robustness set.
"""
