"""`xquad-hil sweep`: flight campaigns (a grid of KK-2 gains, airframe, wind and
sensor values, times seeds) flown on a Dask cluster, one flight per task.

spec: the strict SPEC.toml and the flight plan (deterministic order).
metrics: the observer that turns one flight into one results row.
worker: what runs inside a Dask worker (one flight, the KK-2 in the same process).
results: results.csv (atomic rewrites, resume), the summary and its ranking.
run: the Dask side (local cluster or --scheduler), progress, faults, resume.
bench: throughput and overhead figures (`xquad-hil sweep --bench`).
"""
