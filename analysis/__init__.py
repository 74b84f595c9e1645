"""Records of a run, live and offline.

- `analysis.rundir`: the files of a run directory (generations.csv, summary.json, F_s), written
  during a run and read after it.
- `analysis.live`: what runs during a run: the recorder node (`python -m swarmevo.analysis.live.recorder`,
  distributed mode) and the rerun recording writer (`recording.rrd`, both modes).
- `analysis.offline`: what runs after: measures, statistics, figures, the report
  (`swarmevo analyze`), the rerun recording reader, and the run directory check (`swarmevo check`).
"""
