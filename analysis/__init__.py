"""lockup-twin's analysis layer: tracking the rod in frames, events from
recordings, replay and sim-vs-experiment review in rerun, the paper's figures."""
