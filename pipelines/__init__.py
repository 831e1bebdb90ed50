"""Staged batch jobs. Each stage module has `HELP`, a typed `Config` (a dataclass whose fields
each carry a one-line docstring; `lftools STAGE` derives its command line, help included, from
it through `pipelines.common.add_config_args`) and a `main(cfg)` that loads, calls `lftools`,
writes, and stores its resolved config beside its output for provenance. A stage imports
`lftools` and `pipelines.common`, never another stage."""
