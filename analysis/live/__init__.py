"""During a run: the recorder node (distributed mode) and the rerun recording writer (both modes)."""
