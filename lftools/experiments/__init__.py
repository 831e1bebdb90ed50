"""Experiments, not library: the benchmarks (`bench`) and the failure sweeps (`stability`)
behind `make bench` and `make stability`. No module of the library imports this package."""
