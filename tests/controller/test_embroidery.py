"""Embroidery delivery, names, the operator's session, the mock machine and the service."""

from __future__ import annotations

import hashlib
import time

import pyembroidery
import pytest

from controller.embroidery import (
    EmbroideryService,
    MachineSession,
    Stage,
    blocks_from_counts,
    blocks_from_design,
    check_fat_name,
    deliver,
    is_short_name,
    to_short_name,
)
from controller.errors import DeliveryError, SessionError
from controller.mock import FaultyFs, MockEmbroideryMachine, VolumeFaults
from controller.transports import FolderTransport


def write_design(path, counts=(120, 80)):
    """An EXP file with one colour block per count (short stitches)."""
    pattern = pyembroidery.EmbPattern()
    x = 0
    for i, count in enumerate(counts):
        if i:
            pattern.add_command(pyembroidery.COLOR_CHANGE)
        for _ in range(count):
            x = (x + 7) % 200
            pattern.add_stitch_absolute(pyembroidery.STITCH, x, (x * 3) % 150)
        pattern.add_stitch_relative(pyembroidery.JUMP, 30, 0)
    pattern.add_command(pyembroidery.END)
    pyembroidery.write_exp(pattern, str(path))
    return path


@pytest.fixture
def design(tmp_path):
    return write_design(tmp_path / "pouch design.exp")


@pytest.fixture
def stick(tmp_path):
    root = tmp_path / "STICK"
    root.mkdir()
    return root


def _only(root):
    return sorted(p.name for p in root.iterdir())


# ----------------------------------------------------------------- names
@pytest.mark.parametrize(
    ("bad", "why"),
    [("a/b.exp", "separator"), ("..", "folder"), ("x:y.exp", "forbids"), ("pouch.exp.", "ends with"),
     ("CON.exp", "reserved"), ("caf\u00e9.exp", "non-ASCII"), ("x" * 252 + ".exp", "longer"), ("", "empty")],
)
def test_unsafe_names_are_refused(bad, why):
    with pytest.raises(DeliveryError, match=why):
        check_fat_name(bad)


def test_short_names():
    assert to_short_name("My pouch v2.exp") == "MYPOUCHV.EXP"
    assert to_short_name("My pouch v2.exp", taken=["MYPOUCHV.EXP"]) == "MYPOUC~1.EXP"
    assert to_short_name("My pouch v2.exp", taken=["mypouchv.exp", "MYPOUC~1.EXP"]) == "MYPOUC~2.EXP"
    assert to_short_name("con.dst") == "CON_.DST"
    assert to_short_name("a.b.c.jef") == "ABC.JEF"
    assert is_short_name("MYPOUCHV.EXP") and not is_short_name("mypouchlong.exp")
    assert all(is_short_name(to_short_name(n)) for n in ["x y z.exp", "éa.dst", "longname_with_stuff.pes"])
    with pytest.raises(DeliveryError, match="no letters"):
        to_short_name("***.exp")


# -------------------------------------------------------------- delivery
def test_delivery_writes_verifies_and_leaves_nothing_else(design, stick):
    receipt = deliver(design, stick)
    assert receipt.name == "pouch design.exp" and receipt.path == stick / "pouch design.exp"
    assert receipt.sha256 == hashlib.sha256(design.read_bytes()).hexdigest()
    assert (stick / receipt.name).read_bytes() == design.read_bytes()
    assert _only(stick) == ["pouch design.exp"]
    assert receipt.eject.startswith("not ejected")


def test_delivery_with_83_names_and_eject_on_a_plain_folder(design, stick):
    first = deliver(design, stick, fat83=True, eject=True)
    second = deliver(design, stick, fat83=True)
    assert (first.name, second.name) == ("POUCHDES.EXP", "POUCHD~1.EXP")
    assert "not a mount point" in first.eject
    assert _only(stick) == ["POUCHDES.EXP", "POUCHD~1.EXP"]


def test_delivery_refusals_write_nothing(design, stick, tmp_path):
    deliver(design, stick, name="POUCH.EXP")
    with pytest.raises(DeliveryError, match="already exists"):
        deliver(design, stick, name="POUCH.EXP")
    deliver(design, stick, name="POUCH.EXP", overwrite=True)
    with pytest.raises(DeliveryError, match="not a machine embroidery file"):
        deliver(design, stick, name="pouch.txt")
    with pytest.raises(DeliveryError, match="separator"):
        deliver(design, stick, name="../escape.exp")
    with pytest.raises(DeliveryError, match="does not exist"):
        deliver(design, tmp_path / "unplugged")
    with pytest.raises(DeliveryError, match="does not exist"):
        deliver(tmp_path / "none.exp", stick)
    with pytest.raises(DeliveryError, match="empty"):
        deliver(b"", stick, name="E.EXP")
    assert _only(stick) == ["POUCH.EXP"]
    assert not (tmp_path / "escape.exp").exists() and not (tmp_path / "unplugged").exists()


@pytest.mark.parametrize(
    ("faults", "words"),
    [
        (VolumeFaults(free_bytes=1000), "is full"),
        (VolumeFaults(full_after=100), "is full"),
        (VolumeFaults(read_only=True), "read-only"),
        (VolumeFaults(vanish_after=200), "went away"),
        (VolumeFaults(corrupt_readback=True), "does not match"),
    ],
)
def test_volume_faults_give_a_clear_error_and_leave_nothing_half_written(design, stick, faults, words):
    volume = FolderTransport(stick, fs=FaultyFs(stick, faults))
    with pytest.raises(DeliveryError, match=words) as err:
        deliver(design, volume, name="POUCH.EXP")
    assert err.value.hint
    if stick.exists():
        assert _only(stick) == []


def test_an_exp_goes_with_its_inf_colour_file(design, stick):
    inf = design.with_suffix(".inf")
    inf.write_bytes(b"\x00\x00\x00\x01" + b"colours" * 10)
    receipt = deliver(design, stick)
    assert receipt.companions == ("pouch design.inf",)
    assert (stick / "pouch design.inf").read_bytes() == inf.read_bytes()
    short = deliver(design, stick, fat83=True)
    assert (short.name, short.companions) == ("POUCHDES.EXP", ("POUCHDES.INF",))
    assert _only(stick) == ["POUCHDES.EXP", "POUCHDES.INF", "pouch design.exp", "pouch design.inf"]
    # an INF already there is not overwritten unless asked, and then nothing is written
    with pytest.raises(DeliveryError, match="POUCH.INF already exists"):
        (stick / "POUCH.INF").write_bytes(b"old")
        deliver(design, stick, name="POUCH.EXP")
    assert not (stick / "POUCH.EXP").exists()
    assert deliver(design, stick, name="POUCH.EXP", overwrite=True).companions == ("POUCH.INF",)


def test_a_failed_inf_takes_its_exp_off_the_volume_again(design, stick):
    design.with_suffix(".inf").write_bytes(b"\x00" * 4096)
    volume = FolderTransport(stick, fs=FaultyFs(stick, VolumeFaults(full_after=design.stat().st_size + 100)))
    with pytest.raises(DeliveryError, match="could not be written.*removed again"):
        deliver(design, volume, name="POUCH.EXP")
    assert _only(stick) == []


def test_vanished_volume_before_delivery(design, stick):
    volume = FolderTransport(stick)
    stick.rmdir()
    with pytest.raises(DeliveryError, match="not mounted, or unplugged"):
        deliver(design, volume)


# --------------------------------------------------------------- session
def test_blocks_from_design_reads_stitch_counts(design):
    blocks = blocks_from_design(design, spm=600)
    assert [b.stitches for b in blocks] == [120, 80]
    assert 120 * 0.1 < blocks[0].seconds < 120 * 0.1 + 5.0  # stitches at 600 spm plus jumps and trims
    assert blocks[1].instruction


def test_session_walks_through_the_operator_steps():
    now = [0.0]
    seen = []
    session = MachineSession(
        blocks_from_counts([400, 200], spm=400, names=["lacing", "tunnels"]),
        clock=lambda: now[0], on_change=seen.append,
    )
    assert session.stage is Stage.NEW and session.estimate_s == pytest.approx(90.0)
    with pytest.raises(SessionError, match="deliver the design"):
        session.confirm_hoop()
    session.delivered("POUCH.EXP")
    assert "hoop" in session.status().waiting_for
    session.confirm_hoop()
    session.start()
    now[0] = 30.0
    status = session.status()
    assert status.stage == "stitching" and status.fraction == pytest.approx(30 / 90)
    assert status.eta_s == pytest.approx(60.0) and status.waiting_for is None
    with pytest.raises(SessionError, match="not the last"):
        session.confirm_complete()
    session.reached_colour_stop()
    status = session.status()
    assert status.stage == "colour_stop" and "tunnels" in status.waiting_for and status.eta_s == pytest.approx(30.0)
    session.confirm_colour_change()
    assert session.block == 1
    now[0] = 45.0
    assert session.status().fraction == pytest.approx(75 / 90)
    session.machine_progress(1, 100)
    assert session.status().stitches_done == 500
    session.confirm_complete()
    assert session.stage is Stage.DONE and session.status().fraction == 1.0
    with pytest.raises(SessionError):
        session.start()
    assert [e[1] for e in session.events] == [
        Stage.NEW, Stage.DELIVERED, Stage.READY, Stage.STITCHING, Stage.COLOUR_STOP, Stage.STITCHING,
        Stage.FINISHED, Stage.DONE,
    ]
    assert seen and seen[-1].stage == "done"


def test_session_abort():
    session = MachineSession(blocks_from_counts([10]), "A.EXP")
    session.abort("thread broke")
    assert session.stage is Stage.ABORTED and session.status().last_error == "thread broke"
    session.abort("again")  # final: no change
    assert session.status().last_error == "thread broke"


# ------------------------------------------------------ machine and service
def test_mock_machine_stitches_and_stops_at_the_colour_change(design, stick):
    deliver(design, stick, name="POUCH.EXP")
    events = []
    machine = MockEmbroideryMachine(stick, spm=600, time_scale=200.0, on_event=lambda *e: events.append(e))
    assert machine.designs() == ["POUCH.EXP"]
    machine.load("POUCH.EXP")
    machine.start()
    deadline = time.monotonic() + 5
    while machine.state != "colour_stop" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert machine.state == "colour_stop" and machine.stitches_done == 120
    time.sleep(0.05)
    assert machine.state == "colour_stop"  # waits for the operator
    machine.continue_()
    while machine.state != "finished" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert machine.state == "finished"
    kinds = [e[0] for e in events]
    assert kinds.index("colour_stop") < kinds.index("finished")
    with pytest.raises(DeliveryError, match="cannot find"):
        machine.load("OTHER.EXP")


def test_service_delivers_then_follows_the_machine(design, stick):
    statuses = []
    machine = MockEmbroideryMachine(stick, spm=600, time_scale=200.0)
    service = EmbroideryService(stick, machine=machine, on_status=statuses.append, spm=600)
    service.deliver(design, fat83=True)
    status = service.wait(5.0)
    assert status.stage == "delivered" and status.design == "POUCHDES.EXP"
    assert service.receipt.sha256 == hashlib.sha256(design.read_bytes()).hexdigest()
    service.confirm_hoop()
    service.start()
    deadline = time.monotonic() + 5
    while service.status.stage != "colour_stop" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert service.status.stage == "colour_stop" and service.status.waiting_for
    service.confirm_colour_change()
    while service.status.stage != "finished" and time.monotonic() < deadline:
        time.sleep(0.01)
    service.confirm_complete()
    assert service.status.stage == "done" and service.status.fraction == 1.0
    assert any(s.stage == "stitching" and 0 < s.fraction < 1 for s in statuses)


def test_service_reports_a_failed_delivery(design, stick):
    volume = FolderTransport(stick, fs=FaultyFs(stick, VolumeFaults(read_only=True)))
    service = EmbroideryService(volume)
    service.deliver(design)
    status = service.wait(5.0)
    assert status.stage == "failed" and "read-only" in status.last_error
    with pytest.raises(SessionError, match="No design"):
        service.confirm_hoop()


def test_service_abort_stops_the_machine(design, stick):
    machine = MockEmbroideryMachine(stick, spm=60, time_scale=1.0)
    service = EmbroideryService(stick, machine=machine)
    service.deliver(design, name="POUCH.EXP")
    service.wait(5.0)
    service.confirm_hoop()
    service.start()
    time.sleep(0.05)
    service.abort("operator stop")
    assert machine.state == "stopped"
    assert service.status.stage == "aborted" and service.status.last_error == "operator stop"


def test_service_without_a_reporting_machine_uses_the_given_estimate(design, stick):
    blocks = blocks_from_counts([800, 400], spm=400, names=["lacing", "tunnels"],
                                instructions=["", "Cut the lacing thread, change thread and bobbin."])
    service = EmbroideryService(stick)
    service.deliver(design, name="POUCH.EXP", blocks=blocks)
    status = service.wait(5.0)
    assert status.stage == "delivered" and status.eta_s == pytest.approx(180.0)
    assert service.session.estimate_s == pytest.approx(180.0)
    service.confirm_hoop()
    service.start()
    assert service.status.stage == "stitching" and service.status.waiting_for is None
    service.confirm_colour_change()  # a real machine reports nothing: the operator's word moves it on
    assert service.status.block == 1 and service.status.eta_s <= 60.0 + 1e-6
    service.confirm_complete()
    assert service.status.stage == "done"
