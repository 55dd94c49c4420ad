"""What drives the world in time: the real-time simulator over UDP, and lockstep."""
