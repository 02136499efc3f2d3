"""Message bridge, rclpy-free: ROS images to arrays, frames to output messages, settings."""
