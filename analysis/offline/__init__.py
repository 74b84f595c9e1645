"""After a run: measures, statistics, figures, the experiment report, reading a recording back,
and checking a run directory."""
