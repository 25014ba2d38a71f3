"""The ROS graph's conventions, pure (no rclpy): topic names, input-sample stamps and the
DDS network a process joins.
"""
