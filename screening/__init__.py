"""Screening: one or more skulls against a photo set, on Dask, results in a database.

`keys` names a comparison (SHA-256 of the skull and photo records, the model's id, the options' hash),
`photos` reads and checks photo records, `db` is the results database (SQLAlchemy Core: SQLite by
default, PostgreSQL by URL), `engine` runs batches of `matching.compare.compare_pair` in-process or on a
Dask cluster, `rank` and `report` turn stored rows into per-skull rankings (CSV, JSON, offline HTML).
The package sits above `matching/` and `render/`: it calls the comparison, never re-implements it.
"""
