"""The processes of a split real-time test, and the launcher that starts and watches them.

* the loop nodes, soil, compensator and the table node, the emulator or the link to a
  lab's table controller (:mod:`rtdsst.nodes.soil`, ..., :mod:`rtdsst.nodes.link`): each
  a :class:`rtdsst.nodes.runner.LoopNode` (build, step, safe stop) run by the one
  lifecycle of :mod:`rtdsst.nodes.runner` over the bus of :mod:`rtdsst.nodes.runtime`;
* the recorder (:mod:`rtdsst.nodes.recorder`): every message to MCAP;
* the launcher (:mod:`rtdsst.nodes.launcher`, the ``rtdsst-up`` command).

They share their exit codes, session, heartbeat and signal handling
(:mod:`rtdsst.nodes.session`). Start one node with ``rtdsst node NAME``.
"""

#: Module of each process ``rtdsst node NAME`` runs: a loop node module defines ``NODE``
#: (its :class:`~rtdsst.nodes.runner.LoopNode` class), the recorder ``run_node(options)``.
NODE_MODULES = {
    "soil": "rtdsst.nodes.soil",
    "compensator": "rtdsst.nodes.compensator",
    "emulator": "rtdsst.nodes.emulator",
    "link": "rtdsst.nodes.link",
    "recorder": "rtdsst.nodes.recorder",
}


def run_process(name: str, options, cohosted=()) -> int:
    """Run process ``name`` (:data:`NODE_MODULES`) with ``options``; returns its exit code.

    ``cohosted``: ``(name, options)`` of further loop nodes stepped in this process after
    it, on its clock (:func:`rtdsst.nodes.runner.run_nodes`).
    """
    import importlib

    from rtdsst.errors import ConfigError

    module = importlib.import_module(NODE_MODULES[name])
    if getattr(module, "NODE", None) is None and not cohosted:
        return int(module.run_node(options))
    from rtdsst.nodes.runner import run_nodes

    members = []
    for node_name, node_options in ((name, options), *cohosted):
        node_class = getattr(importlib.import_module(NODE_MODULES[node_name]), "NODE", None)
        if node_class is None:
            raise ConfigError(f"rtdsst node {name} --and ...: the {node_name} is not a loop node; only loop "
                              "nodes share a process")
        members.append((node_class(), node_options))
    return run_nodes(members)
