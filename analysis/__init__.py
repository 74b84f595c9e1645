"""Records of a run, live and offline.

- `analysis.rundir`: the run directory's one owner (RunDirectory: every file name, the config read
  through the validator, the summary schema and finish()), its records and F_s.
- `analysis.live`: what runs during a run: the recorder node (`python -m swarmevo.analysis.live.recorder`,
  distributed mode) and the rerun recording writer (`recording.rrd`, both modes).
- `analysis.offline`: what runs after: measures, statistics, figures, the report
  (`swarmevo analyze`), the rerun recording reader, and the run directory check (`swarmevo check`).
"""
