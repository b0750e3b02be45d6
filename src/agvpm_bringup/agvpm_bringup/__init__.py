"""agvpm_bringup: the motion-base controller, closed loop, maneuver publisher and the tools
(launcher, recorder, player, monitor, echo, analysis, plots) of the agvpm suite."""
