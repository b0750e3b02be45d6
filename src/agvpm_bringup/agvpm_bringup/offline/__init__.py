"""Offline processing of bags: whole-bag analysis, sample motions, vectorised CDR and MCAP.

Everything here works on whole arrays of messages at once (no rclpy, no message classes):

* :mod:`.cdr` -- CDR (de)serialization of flat ROS messages as numpy structured arrays;
* :mod:`.bagfast` -- reading one topic of an MCAP bag through its message indexes, and
  writing a rosbag2-style MCAP bag from blocks of equal-layout messages;
* :mod:`.analysis` -- the library chain over a whole command stream, what the live
  controller would publish for it, and the feasibility report;
* :mod:`.motions` -- the sample motions of ``bags/`` (paper maneuvers, flight-sim motions).

The tools ``agvpm analyze``, ``agvpm plot`` and ``agvpm make_bags`` are thin command lines
on top of these modules.
"""
