"""Secured multi-host Zenoh on loopback: mutual TLS refuses strangers, the ACL drops unauthorised commands.

Certificates are generated for the test (openssl CLI). One router (mTLS + the ACL of
:func:`rtdsst.bridge.security.access_control`) listens on a free loopback port; the
emulator stand-in is a client subscribing to the table command and the reference.
"""

from __future__ import annotations

import json
import shutil
import socket
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

from rtdsst.bridge import security, wire  # noqa: E402
from rtdsst.errors import ConfigError  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl CLI needed to make certificates")

RUN = "sectest"
KEYS = wire.Keys(RUN)
SETTLE_S = 0.6  # declarations propagate through the router
N_PUTS = 10


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    base = tmp_path_factory.mktemp("pki")
    files = security.make_test_pki(base / "lab", security.ROLES + ("intruder",))
    # A certificate with the compensator's name, but from another CA.
    rogue = security.make_test_pki(base / "rogue", ("compensator",), ca_name="not-the-lab-ca")
    files["rogue"] = rogue["compensator"]
    return files


@pytest.fixture(scope="module")
def router(pki):
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    session = zenoh.open(security.to_zenoh_config(security.router_config(pki["router"], [endpoint])))
    yield endpoint
    session.close()


def _client(files, endpoint):
    return zenoh.open(security.to_zenoh_config(security.client_config(files, [endpoint])))


def _put_from(session, key, payload, n=N_PUTS):
    pub = session.declare_publisher(key)
    for _ in range(n):
        pub.put(payload)
        time.sleep(0.01)


def test_acl_gives_each_key_exactly_the_writers_of_the_role_table():
    acl = security.access_control()
    assert acl["default_permission"] == "deny"
    by_subject = {s["id"]: s.get("cert_common_names") for s in acl["subjects"]}
    assert by_subject["compensator"] == ["rtdsst-compensator"]
    assert by_subject["soil"] == ["rtdsst-soil"]
    rules = {r["id"]: r for r in acl["rules"]}
    writable = {}
    for rule in rules.values():
        if rule["id"].startswith("publish-"):
            assert rule["flows"] == ["ingress"] and rule["messages"] == ["put"]
            for key in rule["key_exprs"]:
                writable.setdefault(key, set()).add(rule["id"].removeprefix("publish-"))
    assert writable == {f"rtdsst/*/{tail}": set(roles) for tail, roles in security.WRITERS.items()}
    # what every identity gets: subscribing and receiving, never a put
    for rule_id in next(p for p in acl["policies"] if p["id"] == "everyone")["rules"]:
        assert "put" not in rules[rule_id]["messages"] or rules[rule_id]["flows"] == ["egress"]
    # the recorder's taps are written (the secured profile's recorder waits for them), each by its node only
    for node in ("soil", "compensator") + wire.TABLE_NODES:
        assert security.WRITERS[f"node/{node}/tap"] == (node,)
    # the table data: the two table nodes (one of them runs), no other role
    for tail in ("table/measurement", "table/ramp"):
        assert set(security.WRITERS[tail]) == set(wire.TABLE_NODES)


def _docs_role_table() -> dict:
    """The table of docs/security.md's "Who may publish what": key tail -> roles."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "security.md").read_text()
    section = text.split("## Who may publish what", 1)[1].split("\n## ", 1)[0]
    table = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or not cells[0].startswith("`") or "---" in line:
            continue
        roles = tuple(r.strip().strip("`") for r in cells[1].split(","))
        for key in cells[0].split(","):
            table[key.strip().strip("`")] = roles
    return table


def test_the_role_table_of_the_docs_is_the_code_s():
    assert _docs_role_table() == dict(security.WRITERS)


def test_every_process_publishes_only_on_keys_of_the_role_table():
    """The keys the processes declare publishers on (wire's channels and per-node keys) are all in the table."""
    from rtdsst.nodes.session import LAUNCHER_NAME

    keys = wire.Keys(RUN)
    base = f"rtdsst/{RUN}/"
    used = {keys.data(ch) for outs in wire.NODE_OUTPUTS.values() for ch in outs}
    used |= {keys.ramp, keys.control, keys.abort, keys.status(LAUNCHER_NAME), keys.status("recorder")}
    for node in ("soil", "compensator") + wire.TABLE_NODES:
        used |= {keys.status(node), keys.event(node), keys.tap(node)}
    assert {k.removeprefix(base) for k in used} == set(security.WRITERS)


def test_config_helpers_refuse_bad_input(tmp_path, pki):
    with pytest.raises(ConfigError, match="no such file"):
        security.TlsFiles(tmp_path / "ca.pem", tmp_path / "x.pem", tmp_path / "x.key")
    with pytest.raises(ConfigError, match="tls/HOST:PORT"):
        security.client_config(pki["soil"], ["tcp/127.0.0.1:7447"])
    with pytest.raises(ConfigError, match="unknown"):
        security.common_name("janitor")


def test_written_profile_loads_as_a_zenoh_config(tmp_path, pki):
    path = security.write_json5(security.client_config(pki["soil"], ["tls/127.0.0.1:7447"]), tmp_path / "soil.json5")
    from rtdsst.bridge.zenoh_config import load_zenoh_config

    conf = load_zenoh_config(str(path))
    assert json.loads(conf.get_json("mode")) == "client"


def test_session_without_the_right_identity_cannot_connect(pki, router, tmp_path):
    # Control: the lab's certificate connects.
    good = _client(pki["emulator"], router)
    good.close()
    # No client certificate at all (only the CA to check the router): refused by mutual TLS.
    no_cert = {"mode": "client", "connect": {"endpoints": [router]},
               "scouting": {"multicast": {"enabled": False}},
               "transport": {"link": {"tls": {"root_ca_certificate": str(pki["router"].ca)}}}}
    with pytest.raises(zenoh.ZError):
        zenoh.open(security.to_zenoh_config(no_cert))
    # The compensator's name on a certificate the lab CA did not sign: refused.
    with pytest.raises(zenoh.ZError):
        _client(pki["rogue"], router)
    # Plain TCP to the TLS port: no session.
    plain = {"mode": "client", "connect": {"endpoints": [router.replace("tls/", "tcp/")]},
             "scouting": {"multicast": {"enabled": False}}}
    with pytest.raises(zenoh.ZError):
        zenoh.open(security.to_zenoh_config(plain))


def test_router_without_mtls_would_accept_the_certless_client(pki):
    """Negative control: the refusal above comes from mutual TLS, not from the client's config."""
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    conf = security.router_config(pki["router"], [endpoint])
    conf["transport"]["link"]["tls"]["enable_mtls"] = False
    router = zenoh.open(security.to_zenoh_config(conf))
    try:
        no_cert = {"mode": "client", "connect": {"endpoints": [endpoint]},
                   "scouting": {"multicast": {"enabled": False}},
                   "transport": {"link": {"tls": {"root_ca_certificate": str(pki["router"].ca)}}}}
        zenoh.open(security.to_zenoh_config(no_cert)).close()
    finally:
        router.close()


def test_unauthorised_identity_commands_never_reach_the_emulator(pki, router):
    emulator = _client(pki["emulator"], router)
    received = {KEYS.command: [], KEYS.reference: []}
    subs = [emulator.declare_subscriber(key, lambda s, k=key: received[k].append(s.payload.to_bytes()))
            for key in received]
    compensator = _client(pki["compensator"], router)
    soil = _client(pki["soil"], router)
    intruder = _client(pki["intruder"], router)
    try:
        time.sleep(SETTLE_S)
        _put_from(intruder, KEYS.command, b"intruder")   # authenticated, not authorised
        _put_from(soil, KEYS.command, b"soil")           # a real role, but not the command's
        _put_from(compensator, KEYS.command, b"compensator")
        _put_from(compensator, KEYS.reference, b"compensator")
        _put_from(intruder, KEYS.reference, b"intruder")
        _put_from(soil, KEYS.reference, b"soil")
        time.sleep(SETTLE_S)
    finally:
        for s in (intruder, soil, compensator):
            s.close()
        for sub in subs:
            sub.undeclare()
        emulator.close()
    # The authorised publisher gets through (the channel works), nobody else does.
    assert set(received[KEYS.command]) == {b"compensator"}
    assert len(received[KEYS.command]) >= N_PUTS // 2
    assert set(received[KEYS.reference]) == {b"soil"}
    assert len(received[KEYS.reference]) >= N_PUTS // 2


def test_every_key_has_exactly_its_writers_through_the_router(pki):
    """Each identity puts on every key of the table (and a few outside it): what the router lets
    through is exactly the role table, for this run's keys only (access_control(run=...))."""
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    router = zenoh.open(security.to_zenoh_config(
        security.router_config(pki["router"], [endpoint], security.access_control(run=RUN))))
    writers = ("supervisor", "soil", "compensator", "emulator", "link", "recorder", "intruder")
    clients = {}
    try:
        listener = _client(pki["recorder"], endpoint)  # any identity may subscribe and receive everything
        got = set()
        sub = listener.declare_subscriber("rtdsst/**", lambda s: got.add((str(s.key_expr), s.payload.to_bytes())))
        clients = {name: _client(pki[name], endpoint) for name in writers}
        extra = ["node/soil/other", "node/intruder/status", "table/command/x"]
        keys = [f"rtdsst/{RUN}/{tail}" for tail in (*security.WRITERS, *extra)] + ["rtdsst/another-run/table/command"]
        pubs = [(name, clients[name].declare_publisher(key)) for name in writers for key in keys]
        end = time.monotonic() + 10.0
        while not all(p.matching_status.matching for _, p in pubs) and time.monotonic() < end:
            time.sleep(0.02)
        for _ in range(3):
            for name, pub in pubs:
                pub.put(name.encode())
            time.sleep(0.05)
        time.sleep(SETTLE_S)
        sub.undeclare()
    finally:
        for c in clients.values():
            c.close()
        listener.close()
        router.close()
    expected = {(f"rtdsst/{RUN}/{tail}", role.encode()) for tail, roles in security.WRITERS.items() for role in roles}
    assert got == expected


def test_shipped_templates_match_the_helpers(pki):
    """python/rtdsst/bridge/zenoh/secure-*.json5 load in Zenoh and carry the same ACL as access_control()."""
    from rtdsst.bridge.zenoh_config import profile_path

    router = zenoh.Config.from_file(str(profile_path("local").with_name("secure-router.json5")))
    helper = security.to_zenoh_config({"access_control": security.access_control()})
    assert json.loads(router.get_json("access_control")) == json.loads(helper.get_json("access_control"))
    assert json.loads(router.get_json("transport/link/tls/enable_mtls")) is True
    client = zenoh.Config.from_file(str(profile_path("local").with_name("secure-client.json5")))
    assert json.loads(client.get_json("mode")) == "client"
    assert json.loads(client.get_json("connect/endpoints"))[0].startswith("tls/")
    # shared memory off, as in the bundled profiles (its watchdog threads wake the critical core)
    for conf in (router, client, security.to_zenoh_config(security.client_config(pki["soil"], ["tls/10.0.0.1:7447"])),
                 security.to_zenoh_config(security.router_config(pki["router"], ["tls/127.0.0.1:7447"]))):
        assert json.loads(conf.get_json("transport/shared_memory/enabled")) is False


def test_profile_with_a_missing_certificate_names_the_key(tmp_path, pki):
    from rtdsst.bridge.zenoh_config import load_zenoh_config

    conf = security.client_config(pki["soil"], ["tls/127.0.0.1:7447"])
    conf["transport"]["link"]["tls"]["connect_certificate"] = str(tmp_path / "gone.pem")
    path = security.write_json5(conf, tmp_path / "soil.json5")
    with pytest.raises(ConfigError, match=r"connect_certificate.*gone\.pem.*no such file"):
        load_zenoh_config(str(path))
    # the shipped local profile has no TLS section and still loads
    assert json.loads(load_zenoh_config("local").get_json("mode")) == "peer"


# --- rtdsst-up's watch endpoint (the default profile): read-only for whoever joins on it --------
def _endpoints(args, option):
    return [a.split("=", 1)[1] for a in args if a.startswith(f"{option}=")]


def _mesh_sessions(links, names):
    """Open rtdsst-up's session and its nodes' as the launcher's plan says (in this process).

    Returns ``(side, loop)``: each process's side-bus session, and the loop-bus sessions of
    the nodes that have one.
    """
    from rtdsst.bridge.zenoh_config import SIDE_PROFILE, load_zenoh_config

    profile, listen, connect = links.own
    side = {names[0]: zenoh.open(load_zenoh_config(profile, listen=listen, connect=connect))}
    loop = {}
    for name in names[1:]:
        args = links.node_args[name]
        side[name] = zenoh.open(load_zenoh_config(SIDE_PROFILE, listen=_endpoints(args, "--side-listen"),
                                                  connect=_endpoints(args, "--side-connect")))
        if _endpoints(args, "--listen"):
            loop[name] = zenoh.open(load_zenoh_config("mesh", listen=_endpoints(args, "--listen"),
                                                      connect=_endpoints(args, "--connect")))
    return side, loop


def _forgeries(keys):
    """What an outsider tries: a command, a reference, a measurement, an abort, a heartbeat."""
    now = time.time_ns()
    return {
        keys.command: wire.COMMAND.pack(1, 0, now, (5.0, 0.0, 0.0, 0.0)),
        keys.reference: wire.REFERENCE.pack(1, 0, now, (5.0,) + (0.0,) * 6),
        keys.measurement: wire.MEASUREMENT.pack(1, 0, now, (0.0,) * len(wire.MEASUREMENT.fields)),
        keys.abort: wire.ABORT.pack(1, 0, now, (int(wire.AbortCause.ERROR), -1, 1)),
        keys.status("soil"): wire.STATUS.pack(1, 0, now, (float(wire.NodeState.RUNNING),) + (0.0,) * 7),
    }


def test_the_mesh_plan_keeps_the_loop_s_data_on_a_bus_of_the_loop_s_nodes():
    from rtdsst.bridge.zenoh_config import LOOP_SOCKET_PREFIX, SIDE_PROFILE, plan_run_links

    names = ("up", "soil", "compensator", "emulator", "recorder")
    links = plan_run_links("mesh", names, loop=("soil", "compensator", "emulator"))
    try:
        assert links.own[0] == SIDE_PROFILE and links.watch is None
        directory = links.directory
        for name in names[1:]:
            args = links.node_args[name]
            assert _endpoints(args, "--side-listen") == [f"unixsock-stream/{Path(directory).resolve()}/{name}.sock"]
            loop_sockets = _endpoints(args, "--listen") + _endpoints(args, "--connect")
            assert all(Path(e).name.startswith(LOOP_SOCKET_PREFIX) for e in loop_sockets)
            # the loop bus: the three loop nodes, each pair once; the recorder and up are not on it
            loop_peers = 0 if name == "recorder" else 1 + ("soil", "compensator", "emulator").index(name)
            assert len(loop_sockets) == loop_peers
            assert len(_endpoints(args, "--side-connect")) == names.index(name)  # the side bus: everyone before it
    finally:
        links.close()
    assert not Path(directory).exists()


@pytest.mark.parametrize("read_only", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_the_watch_endpoint_lets_an_outsider_watch_and_drops_everything_it_publishes(read_only):
    from rtdsst.bridge.zenoh_config import SIDE_PROFILE, free_loopback_endpoint, load_zenoh_config, plan_run_links

    names = ("up", "soil", "emulator")
    endpoint = free_loopback_endpoint()
    links = plan_run_links("mesh", names, loop=names[1:], endpoint=endpoint)
    if not read_only:  # negative control: the same links without the access list
        links.own = (SIDE_PROFILE, links.own[1], links.own[2])
    side, loop, outsiders = {}, {}, []
    received = {}

    def keep(name):
        return lambda s: received.setdefault(name, []).append((str(s.key_expr), s.payload.to_bytes()))

    try:
        side, loop = _mesh_sessions(links, names)
        subs = [loop["emulator"].declare_subscriber(KEYS.command, keep("emulator")),
                loop["soil"].declare_subscriber(KEYS.reference, keep("soil")),
                loop["soil"].declare_subscriber(KEYS.measurement, keep("soil")),
                side["soil"].declare_subscriber(KEYS.abort, keep("soil")),
                side["up"].declare_subscriber(KEYS.abort, keep("up")),
                side["up"].declare_subscriber(KEYS.status("*"), keep("up"))]
        client = zenoh.open(load_zenoh_config("watch", connect=[endpoint]))
        peer = zenoh.open(load_zenoh_config("local", listen=["tcp/127.0.0.1:0"], connect=[endpoint]))
        outsiders = [client, peer]
        subs.append(client.declare_subscriber(KEYS.all(), keep("watcher")))
        measurement = loop["emulator"].declare_publisher(KEYS.measurement)
        tap = side["emulator"].declare_publisher(KEYS.tap("emulator"))
        forged = [(o.declare_publisher(key), payload) for o in outsiders for key, payload in _forgeries(KEYS).items()]
        time.sleep(SETTLE_S)
        for _ in range(N_PUTS):
            measurement.put(b"the emulator's")
            tap.put(b"the emulator's tap")
            for pub, payload in forged:
                pub.put(payload)
            time.sleep(0.01)
        time.sleep(SETTLE_S)
        for sub in subs:
            sub.undeclare()
    finally:
        for s in outsiders + list(loop.values()) + list(side.values()):
            s.close()
        links.close()
    watched = [k for k, p in received.get("watcher", []) if p in (b"the emulator's", b"the emulator's tap")]
    assert watched.count(KEYS.tap("emulator")) >= N_PUTS // 2  # it watches the run, in the taps
    assert KEYS.measurement not in watched  # the loop's own bus is private to the loop's nodes
    genuine = {(KEYS.measurement, b"the emulator's")}
    reached = {(who, k) for who in ("emulator", "soil", "up")
               for k, p in received.get(who, []) if (k, p) not in genuine}
    loop_keys = {KEYS.command, KEYS.reference, KEYS.measurement}
    # the loop's keys reach no loop node, access list or not: nothing routes them to the loop bus
    assert not {k for _, k in reached} & loop_keys
    if read_only:
        assert reached == set()
    else:  # without the access list an outsider's abort reaches the run: the test would stop
        assert ("soil", KEYS.abort) in reached and ("up", KEYS.abort) in reached


def test_a_watch_endpoint_beyond_loopback_needs_the_explicit_flag_and_warns():
    from rtdsst.bridge.zenoh_config import ZenohProfileError, check_watch_endpoint, plan_run_links

    assert check_watch_endpoint("tcp/127.0.0.1:7447") == ""
    assert check_watch_endpoint("tcp/localhost:7447") == ""
    assert check_watch_endpoint("tcp/[::1]:7447") == ""
    for remote in ("tcp/0.0.0.0:7447", "tcp/192.168.10.1:7447", "tcp/[::]:7447", "tcp/lab-pc:7447"):
        with pytest.raises(ZenohProfileError, match="--allow-remote-watch"):
            check_watch_endpoint(remote)
        assert "reachable from other machines" in check_watch_endpoint(remote, allow_remote=True)
    for bad in ("udp/127.0.0.1:7447", "unixsock-stream/tmp/x.sock", "tcp/127.0.0.1", "127.0.0.1:7447"):
        with pytest.raises(ZenohProfileError, match="expected tcp/HOST:PORT"):
            check_watch_endpoint(bad)
    with pytest.raises(ZenohProfileError, match="cannot be a read-only watch endpoint"):
        plan_run_links("local", ("up", "soil"), endpoint="tcp/127.0.0.1:7447")
    # a table node started elsewhere joins local's rendezvous: --endpoint places it, on loopback only
    links = plan_run_links("local", ("up", "soil"), endpoint="tcp/127.0.0.1:7447", table_joins=True)
    assert links.own == ("local", ["tcp/127.0.0.1:7447"], []) and links.watch is None
    assert links.node_args["soil"] == ["--connect", "tcp/127.0.0.1:7447"]
    assert links.join == "--zenoh local --connect tcp/127.0.0.1:7447"
    with pytest.raises(ZenohProfileError, match="--zenoh secure"):
        plan_run_links("local", ("up", "soil"), endpoint="tcp/0.0.0.0:7447", allow_remote=True, table_joins=True)
    with pytest.raises(ZenohProfileError, match="needs zenoh.tls_dir"):
        plan_run_links("secure", ("up", "soil"))


def test_the_secure_plan_gives_each_process_its_own_certificate(pki, tmp_path):
    from rtdsst.bridge.zenoh_config import load_zenoh_config, plan_run_links

    lab = pki["soil"].ca.parent
    links = plan_run_links("secure", ("up", "soil", "compensator", "link", "recorder"), run=RUN, tls_dir=str(lab))
    try:
        for name, role in (("up", "supervisor"), ("soil", "soil"), ("link", "link"), ("recorder", "recorder")):
            path = links.own[0] if name == "up" else links.node_args[name][1]
            conf = load_zenoh_config(path)
            assert json.loads(conf.get_json("mode")) == "client"
            assert json.loads(conf.get_json("transport/link/tls/connect_certificate")) == str(lab / f"{role}.pem")
            assert json.loads(conf.get_json("connect/endpoints")) == [links.watch]
        assert links.watch.startswith("tls/127.0.0.1:")
    finally:
        links.close()
    (tmp_path / "ca.pem").write_text("x")
    with pytest.raises(ConfigError, match=r"router\.pem: no such file"):
        plan_run_links("secure", ("up", "soil"), tls_dir=str(tmp_path))


def test_rtdsst_up_refuses_a_remote_watch_endpoint_unless_told_and_then_warns(capsys):
    from rtdsst.cli.up import build_parser, launch_options
    from rtdsst.nodes.launcher import Launcher

    def launcher(*argv):
        return Launcher(launch_options(build_parser().parse_args(list(argv))))

    with pytest.raises(ConfigError, match="--allow-remote-watch"):
        launcher("--endpoint", "tcp/0.0.0.0:7447")
    capsys.readouterr()
    assert launcher("--endpoint", "tcp/0.0.0.0:7447", "--allow-remote-watch").config.zenoh.profile == "mesh"
    err = capsys.readouterr().err
    assert err.startswith("rtdsst-up: warning: the watch endpoint tcp/0.0.0.0:7447 is reachable from other machines")
    launcher("--endpoint", "tcp/127.0.0.1:7447")  # loopback: no flag, no warning
    assert capsys.readouterr().err == ""
    with pytest.raises(ConfigError, match="cannot be a read-only watch endpoint"):
        launcher("--endpoint", "tcp/127.0.0.1:7447", "--zenoh", "local")
    with pytest.raises(ConfigError, match="expected tls/HOST:PORT"):
        launcher("--endpoint", "tcp/127.0.0.1:7447", "--zenoh", "secure")
