"""The Celery settings that make jobs durable, checked on the app the worker and API build."""

import os
import subprocess
import sys

from services.common.settings import Settings
from services.worker.celery_app import STAGE_TASKS, make_celery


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
