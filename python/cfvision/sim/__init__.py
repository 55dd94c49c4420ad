"""The simulated Crazyflie: physics, camera renderer, CRTP-over-UDP server, lockstep runner."""
