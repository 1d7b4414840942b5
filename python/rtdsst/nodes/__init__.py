"""The processes of a split real-time test: soil, compensator, emulator (and recorder).

Each node is a read -> update -> write loop around one block of :mod:`rtdsst.loop`,
talking over Zenoh with the messages of :mod:`rtdsst.bridge.wire`. Start one with
``rtdsst node NAME --config FILE``; ``rtdsst-up`` starts them all.
"""

NODE_MODULES = {
    "soil": "rtdsst.nodes.soil",
    "compensator": "rtdsst.nodes.compensator",
    "emulator": "rtdsst.nodes.emulator",
    "recorder": "rtdsst.nodes.recorder",
}
