"""Exports of a vsp recording to other tools: a ROS 2 bag (:mod:`vsp.export.ros2`) and an annotated video
(:mod:`vsp.export.video`). Both refuse a bad input or output with one line and leave no file behind
(:mod:`vsp.export.output`)."""
