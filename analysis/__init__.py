"""Run records, rerun recording, measures, statistics, figures and the experiment report."""
