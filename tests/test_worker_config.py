"""The Celery settings that make jobs durable, checked on the app the worker and API build."""

import os
import subprocess
import sys

import pytest

from services.common.settings import Settings
from services.worker.celery_app import STAGE_TASKS, make_celery
from tests.service_support import port_open, scratch_postgres_database


def test_durable_delivery_settings(tmp_path):
    settings = Settings(data_dir=tmp_path, stage_time_limits_s={"segment": 600, "surface": 120})
    conf = make_celery(settings).conf
    assert conf.task_acks_late and conf.task_reject_on_worker_lost
    assert conf.worker_prefetch_multiplier == 1
    assert conf.broker_transport_options["visibility_timeout"] > 600
    assert conf.task_annotations[STAGE_TASKS["segment"]]["time_limit"] == 600
    assert conf.task_annotations[STAGE_TASKS["surface"]]["time_limit"] == 120
    assert conf.task_annotations[STAGE_TASKS["surface"]]["soft_time_limit"] < 120
    assert conf.task_default_queue == settings.queue


def test_tokens_are_kept_only_as_hashes(tmp_path):
    settings = Settings(data_dir=tmp_path, api_tokens="clinic-a:secret-token-1,clinic-b:secret-token-2")
    assert set(settings.token_tenants.values()) == {"clinic-a", "clinic-b"}
    assert all("secret" not in digest for digest in settings.token_tenants)


def test_the_worker_runs_openblas_on_one_thread():
    # a fresh process without the variable, as `celery -A services.worker.tasks worker` starts: the package sets it
    # before NumPy loads, and OpenBLAS then reports one thread
    code = (
        "import services.worker.tasks\n"
        "from ivccommon.placement.wall import _openblas_thread_controls\n"
        "controls = _openblas_thread_controls()\n"
        "print(len(controls), [get() for get, _ in controls])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=True)
    count, threads = out.stdout.split(" ", 1)
    assert int(count) >= 1 and threads.strip() == "[" + ", ".join(["1"] * int(count)) + "]"


@pytest.mark.skipif(not port_open("127.0.0.1", 5432), reason="PostgreSQL is not running on 127.0.0.1:5432")
def test_a_forked_pool_process_talks_to_the_database_on_its_own_session(tmp_path):
    """The worker's main process connects when it creates the tables; a prefork child that inherited that
    pooled connection shared one PostgreSQL session with its siblings, and their statements interleaved
    ("prepared statement ... does not exist": the stage failed, and so did recording it, leaving the job
    running). After Celery's worker_process_init the child's server session is its own."""
    code = (
        "import os\n"
        "from celery.signals import worker_process_init\n"
        "from sqlalchemy import text\n"
        "import services.worker.tasks as tasks\n"
        "def backend():\n"
        "    with tasks.engine.connect() as connection:\n"
        "        return connection.execute(text('SELECT pg_backend_pid()')).scalar()\n"
        "parent = backend()\n"
        "read, write = os.pipe()\n"
        "if os.fork() == 0:\n"
        "    worker_process_init.send(sender=None)\n"
        "    os.write(write, str(backend()).encode())\n"
        "    os._exit(0)\n"
        "os.wait()\n"
        "print(parent, os.read(read, 64).decode())\n"
    )
    with scratch_postgres_database() as url:
        env = {**os.environ, "IVC_DATABASE_URL": url, "IVC_DATA_DIR": str(tmp_path)}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    parent, child = out.stdout.split()
    assert parent != child
