"""Command-line tools: benchmark, demo launcher, report."""
