"""Live view: a Foxglove WebSocket server (``foxglove-sdk``) streaming a run's recorded messages while it runs
(:mod:`vsp.live.server`), or a recording at its own rate (:mod:`vsp.live.replay`)."""
