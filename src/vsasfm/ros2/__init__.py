"""vsasfm on a ROS 2 bus without a ROS installation (the ``ros`` extra: ``cyclonedds``).

- :mod:`~vsasfm.ros2.msgs`: the ROS 2 messages vsasfm exchanges, declared for Cyclone DDS
  under their ROS 2 names (``sensor_msgs::msg::dds_::Image_`` on ``rt/camera/image_raw``);
- :mod:`~vsasfm.ros2.dds`: the participant, restricted to the loopback interface unless
  ``CYCLONEDDS_URI`` is set, topic names and QoS profiles;
- :mod:`~vsasfm.ros2.safety`: the braking ramp, the joint-limit look-ahead, joint names;
- :mod:`~vsasfm.ros2.node`: ``vsasfm node`` (observer + controller at 1 kHz, the tick
  alone in its process) and :mod:`~vsasfm.ros2.camera_proc`, its camera process (images
  decoded and tracked); :mod:`~vsasfm.ros2.clock`: deadlines, real-time priority, the
  command slots;
- :mod:`~vsasfm.ros2.sim_node`: ``vsasfm sim-node`` (the simulator on the same topics).

Nothing here is imported by ``import vsasfm``; the DDS modules import ``cyclonedds``.
See docs/howto/ros2.md.
"""
