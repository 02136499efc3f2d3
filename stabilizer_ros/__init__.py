"""Real-time video stabilization for multirotor cameras, as a ROS 2 package."""
