"""The command port: a Unix-socket JSON-RPC 2.0 server beside the loop, and the loop's side of it.

Outside the loop (the port's thread): :mod:`.server` (sockets, bounds), :mod:`.protocol`
(the wire format and codes), :mod:`.methods`, :mod:`.lease`, :mod:`.planner` (ruckig,
waypoints), :mod:`.commander`. The loop's side is :class:`.handover.LiveReference`: one
reference load per tick and a compiled sample of the motion in force (:mod:`.motion`).
"""
