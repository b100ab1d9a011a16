# Benchmarks: each prints a table with its peer side by side. Never run by ctest.
