"""``bt_ros web``: a live view of running executors, and replay of recordings, in the browser."""
