"""zenoh's own authentication and access control (comms/access.py), on real sessions over
loopback: a router with a run's credentials and access control, the world as that router's own
session, robots as clients. A message that must not pass is sent before one that must, on the
same link, so waiting for the second proves the first was dropped."""

import re
from pathlib import Path

import pytest
import zenoh
from swarmevo.comms import access
from swarmevo.comms.session import free_port, open_session, publisher
from swarmevo.shared import protocol as P

from tests.helpers import twin, wait_for

N = 6


@pytest.fixture
def run(tmp_path: Path):
    """(endpoint, keys, the world's router session, credentials by user)."""
    keys = P.KeyExprs("acl")
    users = [access.robots_user(i, i) for i in range(N)] + ["recorder"]
    creds = {u: access.new_credential(u) for u in users}
    dictionary = access.write_credentials(tmp_path / "users.txt", creds.values())
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    world = open_session("router", listen=[endpoint], users=dictionary,
                         access_control=access.access_control(keys, creds.values(), N))
    yield endpoint, keys, world, creds
    world.close()


def test_sessions_without_a_listed_credential_are_refused(run):
    endpoint, _, _, creds = run
    for credential in (None, access.Credential("robots-3-3", "wrong"),
                       access.Credential("robots-9-9", creds["robots-3-3"].password)):
        security = {} if credential is None else {"credential": credential}
        with pytest.raises(zenoh.ZError):
            open_session("client", [endpoint], **security).close()


def test_a_robot_can_speak_and_hear_only_on_its_own_keys(run):
    endpoint, keys, world, creds = run
    heard: list[str] = []
    subs = [world.declare_subscriber(keys.act("*"), lambda s: heard.append(str(s.key_expr))),
            world.declare_subscriber(keys.broadcast("*"), lambda s: heard.append(str(s.key_expr))),
            world.liveliness().declare_subscriber(keys.alive("robot", "*"), lambda s: heard.append(
                str(s.key_expr)), history=True)]
    robot3 = open_session("client", [endpoint], credential=creds["robots-3-3"])
    got: list[str] = []
    try:
        for r in (4, 3):  # robot 4's keys first: the same link delivers in order
            robot3.declare_subscriber(keys.sense(r), lambda s: got.append(str(s.key_expr)))
            robot3.declare_subscriber(keys.inbox(r), lambda s: got.append(str(s.key_expr)))
        tokens = [robot3.liveliness().declare_token(keys.alive("robot", r)) for r in (4, 3)]
        wait_for(lambda: keys.alive("robot", 3) in heard, 10, "robot 3's token")
        forged = [publisher(robot3, k) for k in (keys.act(4), keys.broadcast(4))]
        own = [publisher(robot3, k) for k in (keys.act(3), keys.broadcast(3))]
        senses = [publisher(world, keys.sense(r)) for r in (4, 3)]
        inboxes = [publisher(world, keys.inbox(r)) for r in (4, 3)]

        def exchange() -> bool:
            for pub in forged + own + senses + inboxes:
                pub.put(b"x")
            return {keys.act(3), keys.broadcast(3)} <= set(heard) and \
                {keys.sense(3), keys.inbox(3)} <= set(got)

        wait_for(exchange, 10, "robot 3's own messages")
        assert set(heard) == {keys.act(3), keys.broadcast(3), keys.alive("robot", 3)}
        assert set(got) == {keys.sense(3), keys.inbox(3)}
        del tokens
    finally:
        robot3.close()
        for s in subs:
            s.undeclare()


def test_one_live_session_per_credential(run):
    """A second session with robot 3's credential is refused while robot 3 is up if it takes
    robot 3's session id; under another id it gets in, but the router lets none of its puts,
    subscriptions or tokens through, and `unpinned` names it. Once robot 3 has gone, its
    credential logs in again (a restart)."""
    endpoint, keys, world, creds = run
    credential = creds["robots-3-3"]
    heard: list[tuple[str, bytes]] = []
    subs = [world.declare_subscriber(keys.act(3), lambda s: heard.append(
                (str(s.key_expr), s.payload.to_bytes()))),
            world.liveliness().declare_subscriber(keys.alive("robot", "*"), lambda s: heard.append(
                (str(s.key_expr), b"token")), history=True)]
    robot3 = open_session("client", [endpoint], credential=credential)
    pinned = {access.session_id(c) for c in creds.values()}
    assert str(robot3.info.zid()) == access.session_id(credential)
    assert access.unpinned(world, pinned) == set()
    other = None
    try:
        with pytest.raises(zenoh.ZError):
            open_session("client", [endpoint], credential=credential).close()
        other = twin(endpoint, credential, "2" * 32)
        assert access.unpinned(world, pinned) == {"2" * 32}
        got: list[str] = []
        other.declare_subscriber(keys.sense(3), lambda s: got.append(str(s.key_expr)))
        token = other.liveliness().declare_token(keys.alive("robot", 3))
        forged, own = publisher(other, keys.act(3)), publisher(robot3, keys.act(3))
        sense = publisher(world, keys.sense(3))
        robot3.declare_subscriber(keys.sense(3), lambda s: got.append("robot3"))
        wait_for(lambda: own.put(b"robot") or (keys.act(3), b"robot") in heard, 10,
                 "robot 3's ACT")
        wait_for(lambda: sense.put(b"world") or "robot3" in got, 10, "robot 3's SENSE")
        for _ in range(3):
            forged.put(b"twin")
        del token
        other.close()  # the router handles its close after all it sent on that link
        other = None
        wait_for(lambda: not access.unpinned(world, pinned), 10, "the twin's session to close")
        assert (keys.act(3), b"twin") not in heard
        assert (keys.alive("robot", 3), b"token") not in heard
        assert keys.sense(3) not in got
    finally:
        robot3.close()
        if other is not None:
            other.close()
        for s in subs:
            s.undeclare()
    again = wait_for(lambda: _try_open(endpoint, credential), 5, "robot 3's credential again")
    again.close()


def _try_open(endpoint: str, credential: access.Credential) -> zenoh.Session | None:
    try:
        return open_session("client", [endpoint], credential=credential)
    except zenoh.ZError:
        return None


def test_a_robot_cannot_pose_as_the_world_nor_hear_the_run(run):
    """robot 3 puts STATE, END, its own SENSE and INBOX and the world's STATS, and subscribes to
    every key of the run, to STATE and to every TELEMETRY: the router lets none of it through,
    while robot 3's ACT reaches the world, its TELEMETRY the recorder, its SENSE robot 3."""
    endpoint, keys, world, creds = run
    heard: list[str] = []  # what reached the world from robot 3 (its payloads say "robot")
    subs = [world.declare_subscriber(f"{keys.root}/**", lambda s: heard.append(
        str(s.key_expr)) if s.payload.to_bytes() == b"robot" else None)]
    robot3 = open_session("client", [endpoint], credential=creds["robots-3-3"])
    recorder = open_session("client", [endpoint], credential=creds["recorder"])
    got: list[str] = []  # what reached robot 3 from the world (robot 3's own puts also reach
    # its own subscribers, inside its session)

    def on_got(s) -> None:
        if s.payload.to_bytes() == b"world":
            got.append(str(s.key_expr))

    try:
        robot3.declare_subscriber(f"{keys.root}/**", on_got)
        robot3.declare_subscriber(keys.state, on_got)
        robot3.declare_subscriber(keys.telemetry("*"), on_got)
        robot3.declare_subscriber(keys.sense(3), on_got)
        recorded: list[str] = []
        recorder.declare_subscriber(keys.telemetry("*"), lambda s: recorded.append(str(s.key_expr)))
        forged = [publisher(robot3, k) for k in (keys.state, keys.end, keys.sense(3),
                                                 keys.inbox(3), keys.stats("world", "world"))]
        own = publisher(robot3, keys.act(3))
        telemetry = publisher(robot3, keys.telemetry(3))
        state, sense = publisher(world, keys.state), publisher(world, keys.sense(3))

        def exchange() -> bool:
            for pub in [*forged, own, telemetry]:
                pub.put(b"robot")
            for pub in (state, sense):
                pub.put(b"world")
            return keys.act(3) in heard and keys.telemetry(3) in recorded and \
                keys.sense(3) in got

        wait_for(exchange, 10, "robot 3's ACT, its telemetry at the recorder, its SENSE")
        assert set(heard) == {keys.act(3), keys.telemetry(3)}
        assert set(got) == {keys.sense(3)}
    finally:
        robot3.close()
        recorder.close()
        for s in subs:
            s.undeclare()


def test_a_credential_has_one_session_id_as_documented():
    text = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    example = re.search(r"`robots-3-3:0123` → `([0-9a-f]+)`", text)
    assert example and access.session_id(access.Credential("robots-3-3", "0123")) == example[1]
    ids = {access.session_id(access.new_credential("robots-0-0")) for _ in range(50)}
    assert len(ids) == 50 and all(re.fullmatch(r"1[0-9a-f]{31}", i) for i in ids)
    subjects = access.access_control(P.KeyExprs("x"), [access.Credential("recorder", "pw")],
                                     2)["subjects"]
    assert subjects == [{"id": "u0", "usernames": ["recorder"],
                         "zids": [access.session_id(access.Credential("recorder", "pw"))]}]


def test_usernames_outside_the_run_are_named():
    keys = P.KeyExprs("acl")
    for user in ("robots-2-9", "robots-3-1", "admin", "robots-x-1"):
        with pytest.raises(ValueError, match="no role of this run"):
            access.access_control(keys, [access.Credential(user, "pw")], 6)


def test_credential_files_are_owner_only_and_read_back(tmp_path):
    creds = [access.new_credential("world"), access.new_credential("robots-0-4")]
    path = access.write_credentials(tmp_path / "c.txt", creds)
    assert path.stat().st_mode & 0o777 == 0o600
    assert access.read_credentials(path) == creds
    assert path.read_text() == "".join(f"{c.user}:{c.password}\n" for c in creds)
    (tmp_path / "bad.txt").write_text("world password with spaces\n")
    with pytest.raises(ValueError, match="line 1"):
        access.read_credentials(tmp_path / "bad.txt")


DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
COLUMNS = (("put", "ingress"), ("declare_subscriber", "ingress"), ("liveliness_token", "ingress"),
           ("declare_liveliness_subscriber", "ingress"))


def documented_rights() -> dict[str, list[set[str]]]:
    """The table of docs/protocol.md §1.2: user -> the key sets of its four columns."""
    text = DOC.read_text()
    table = text[text.index("| user | may put on |"):].split("\n\n", 1)[0].splitlines()[2:]
    rights = {}
    for row in table:
        cells = [c.strip() for c in row.strip("|").split("|")]
        rights[cells[0].strip("`")] = [set(re.findall(r"`([^`]+)`", c)) for c in cells[1:]]
    return rights


def test_the_documented_rights_are_the_routers():
    keys = P.KeyExprs("r")
    documented = documented_rights()
    assert set(documented) == {"robots-<a>-<b>", *access.ROLES}
    for name, columns in documented.items():
        user = "robots-2-3" if name == "robots-<a>-<b>" else name
        allowed = access.permissions(keys, user, N, broker_in_world=False, record=True)

        def named(message: str, flow: str, allowed: dict = allowed) -> set[str]:
            return {re.sub(r"robot/\d+(?=/|$)", "robot/<id>", k.removeprefix(keys.root + "/"))
                    .replace("2-3", "<a>-<b>") for k in allowed.get((message, flow), [])}

        assert [named(*c) for c in COLUMNS] == columns, name
        # what a node subscribes to is what it receives; whose tokens it watches, it sees
        assert named("put", "egress") == {k.replace("*", "<id>") if k.startswith("robot/")
                                          else k for k in columns[1]}, name
        assert named("liveliness_token", "egress") == columns[3], name
        assert named("declare_subscriber", "egress") == {"**"}
        assert set(allowed) <= {*COLUMNS, ("put", "egress"), ("liveliness_token", "egress"),
                                ("declare_subscriber", "egress")}
