"""The mission: configuration, state machine and per-tick loop."""
