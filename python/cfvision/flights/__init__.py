"""Flights: the one layer that wires a mission to a vehicle and a flight log.

`realtime.fly` flies cflib, to a real Crazyflie or the simulator over UDP (the simulator in a
process of its own, `sim_process` and `sim_child`); `lockstep.fly_lockstep` steps the simulator
with the mission loop itself, in one process. Both build the simulated side the same way
(`simulated`) and say how the flight went with the same summary (`summary`).
"""
