"""Labelled datasets: configuration, pose distributions, per-sample tasks, engines, layout."""
