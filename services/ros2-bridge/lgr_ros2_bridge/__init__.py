"""LGR's ROS 2 bridge: a ROS 2 robot (rmw_zenoh, or DDS behind zenoh-bridge-ros2dds) joins LGR as
the simulator does, and sees LGR's map and goals on its own topics. See README.md."""

__version__ = "0.1.0"
