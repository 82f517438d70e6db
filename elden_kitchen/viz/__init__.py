"""elden_kitchen.viz: recording and viewing kitchen episodes and discovered dependencies (rerun).

- `recording`: `SceneRecorder` (every geom as a rerun primitive per control step, time series, state
  timelines, text logs, camera frames), `open_recording`, `record_episodes`, `default_blueprint`;
- `kitchen`: the kitchen's own series and timelines (melt, cook, heat; stove, butter, meatball) in
  the palette of `elden_kitchen.appearance`, and their per-step logging (`declare_kitchen`,
  `log_kitchen`);
- `dependency_views`: the predicted and true local dependency graphs and their matrices
  (`DependencyLogger`), and training curves (`TrainingRecorder`);
- `rrd`: reading a written `.rrd` back (`Rrd`, `summarize_rrd`);
- `render`: offscreen camera frames (`FrameRenderer`), headless.

rerun-sdk is optional (`pip install "elden-kitchen[viz]"`): it is imported when a recording opens.
The old import paths (`elden_kitchen.recording`, `.dependency_views`, `.rrd`, `.render`) are these
same modules.
"""
