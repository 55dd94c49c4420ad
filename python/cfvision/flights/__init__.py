"""Flights: the one layer that wires a mission to a vehicle and a flight log.

`realtime.fly` flies cflib, to a real Crazyflie or the simulator over UDP; `lockstep.fly_lockstep`
steps the simulator with the mission loop itself. Both build the simulated side the same way
(`simulated`) and say how the flight went with the same summary (`summary`).
"""
