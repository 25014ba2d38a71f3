"""Versioned JSON payloads carried in std_msgs/String (events, run metadata, results)."""
