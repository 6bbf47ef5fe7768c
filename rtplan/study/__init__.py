"""Studies: many plans over a yard, a fleet or a family of yards, run on Dask.

    spec.py      SPEC.toml -> the list of tasks (base scenarios x grid or sample of variations)
    task.py      one pure task: scenario document + settings -> a result row (plan document, metrics)
    table.py     rows streamed into Parquet parts, consolidated into one table; what --resume skips
    execute.py   the tasks on a Dask cluster: retries, error rows, progress
    report.py    PNG plots and a text summary of a finished table

Needs the optional extra `pip install "rtplan[study]"` (dask[distributed], pandas, pyarrow, tqdm).
"""
