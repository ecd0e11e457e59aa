"""rpt: an experiment runner for zero-shot coordination in heterogeneous multi-agent teams."""
