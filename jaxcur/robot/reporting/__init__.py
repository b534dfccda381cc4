"""The run's report: Figs. 6 and 7, summary numbers, overlays and the play video."""
