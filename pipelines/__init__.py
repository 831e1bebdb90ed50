"""Staged batch jobs. Each stage module has a typed `Config` (a dataclass whose fields each
carry a one-line docstring, shown as the option's help), a `main(cfg)` that loads, calls
`lftools`, writes, and stores its resolved config beside its output for provenance."""
