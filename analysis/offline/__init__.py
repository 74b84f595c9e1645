"""After a run: measures, statistics, figures, the experiment report, and reading a recording back."""
