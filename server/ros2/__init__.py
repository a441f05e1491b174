"""A real cell over ROS 2 (ros2_control's standard topics): `Ros2Cell`, the cell file that names
its topics, and `duet plant`, Duet's own MuJoCo cell served over the same interface.

Nothing here imports rclpy at module level except `ros2_cell.py` and `plant.py`'s node; run
`server.ros2.env.ensure()` before importing those (the ROS wheels live outside the main venv).
"""
