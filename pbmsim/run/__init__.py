"""Running a scene: the loop that steps a solver and lands on every frame and event time
(``loop``), and the sinks that receive the frames: the MCAP log (``log_sink``) and its Foxglove
visualization channels (``viz_sink``)."""
