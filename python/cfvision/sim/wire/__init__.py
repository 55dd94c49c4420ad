"""What crosses the radio: CRTP framing, the packets' contents (setpoints, log blocks, params,
memories), the firmware's TOCs, the services that answer them, and the UDP server."""
