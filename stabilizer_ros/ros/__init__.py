"""The ROS 2 glue: the rclpy node and its parameter descriptors."""
