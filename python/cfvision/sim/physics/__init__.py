"""The body: the vehicle under its on-board controllers, its battery, and what it can touch."""
