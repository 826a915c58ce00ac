"""Live Foxglove WebSocket viewer of the ROS graph."""
