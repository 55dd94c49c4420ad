"""The world a flight happens in: the scenario that describes it, the World that steps it."""
