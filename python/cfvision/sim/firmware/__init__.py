"""The on-board firmware around the controllers: commander, high-level planner, supervisor."""
