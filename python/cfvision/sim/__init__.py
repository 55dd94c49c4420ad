"""The simulated Crazyflie, in layers; a module imports only from the layers below its own
(tests/test_architecture.py holds it to this table, from the imports):

    layer  package     holds                                           imports from sim
    6      drivers/    Simulator (real time, UDP), lockstep runner     world, physics, wire, faults
    5      world/      Scenario (the TOML world), World (fixed steps)  firmware, camera, physics,
                                                                       stand, wire, faults
    4      firmware/   commander, high-level planner, supervisor       physics, wire
    3      physics/    vehicle under its controllers, battery, what    stand, wire (the setpoint)
                       it touches (floor, walls, stand), the wind
           camera/     scene, lens, renderer, analog link, SimCamera,  stand, faults
                       the AI-deck stream server
    2      stand.py    where the marker stand is at a time (its path   faults
                       and the marker_moved fault)
    1      wire/       CRTP, setpoints, TOCs, log, params, memory,     nothing
                       the services and the UDP server
           faults.py   the fault schedule every part asks              nothing

Packages of one layer are siblings and never import each other: the body and the camera know
nothing of one another (a scenario describes both), and the wire knows nothing of what flies.
"""
