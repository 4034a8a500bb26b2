import json
import os
import signal
import subprocess
import sys

import pytest

from lanegraph.errors import InputError
from lanegraph.training.run_lock import LOCK_NAME, RunLock

# A second process that takes the lock, says so, and holds it until its stdin closes (or it is killed).
HOLDER = ("import sys; from lanegraph.training.run_lock import RunLock; lock = RunLock(sys.argv[1]).acquire(); "
          "print('locked', flush=True); sys.stdin.read()")


def test_a_held_lock_refuses_a_second_holder_in_one_line_naming_the_folder_and_the_pid(tmp_path):
    run = tmp_path / "run"
    with RunLock(run) as first:  # creates the folder
        assert first.held and json.loads((run / LOCK_NAME).read_text())["pid"] == os.getpid()
        with pytest.raises(InputError) as e:
            RunLock(run).acquire()
        assert str(e.value) == (f"{run}: another training (pid {os.getpid()}) is writing into this run folder; "
                                "wait for it to end or give another --out")
        assert first.acquire() is first  # the holder itself: a no-op
    assert not first.held and (run / LOCK_NAME).read_text() == ""  # released; the file stays, naming no one
    second = RunLock(run).acquire()
    second.release()
    second.release()  # twice: a no-op
    RunLock(tmp_path / "other").acquire().release()  # other folders are other locks


def test_a_lock_held_by_another_process_refuses_and_its_death_frees_it(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(run)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(InputError, match=rf"^{run}: another training \(pid {holder.pid}\) is writing"):
            RunLock(run).acquire()
        holder.send_signal(signal.SIGKILL)  # no clean-up runs: the lock file stays, with the dead pid in it
        holder.wait()
        assert json.loads((run / LOCK_NAME).read_text())["pid"] == holder.pid
        with RunLock(run):  # the kernel dropped the dead holder's lock: the stale file blocks nothing
            probe = subprocess.run([sys.executable, "-c", HOLDER, str(run)], input="", capture_output=True, text=True,
                                   timeout=60)
            assert probe.returncode == 1 and f"pid {os.getpid()}" in probe.stderr  # and now it is ours
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_file_naming_a_process_that_is_gone_blocks_nothing(tmp_path):
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": 2**22 + 12345, "host": "elsewhere"}) + "\n")
    with RunLock(tmp_path) as lock:
        assert lock.held and json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
