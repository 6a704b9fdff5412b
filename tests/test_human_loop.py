"""TEACHER=human: training pauses at each feedback session until a person answers on the page."""
import http.client
import json
import threading

import numpy as np

from hasd_jax import runner
from hasd_jax.config import make_config


def _answer_everything(live, stop, choice="right"):
    """A stand-in person: answers every pair of whatever set the page shows, through HTTP."""
    answered = set()
    while not stop.is_set():
        srv = live.server
        if srv is None:
            stop.wait(0.02)
            continue
        host, port = srv.server_address[:2]
        c = http.client.HTTPConnection(host, port, timeout=5)
        c.request("GET", "/api/state?annotator=anonymous")
        state = json.loads(c.getresponse().read())
        set_id = state.get("set")
        for q in range(state.get("total", 0)):
            if (set_id, q) in answered:
                continue
            c.request("POST", "/api/answer", body=json.dumps({"annotator": "anonymous", "qid": q, "choice": choice,
                                                              "set": set_id}),
                      headers={"Content-Type": "application/json"})
            if c.getresponse().read() is not None:
                answered.add((set_id, q))
        c.close()
        stop.wait(0.05)


def test_human_teacher_sessions_wait_for_answers(tmp_path):
    from hasd_jax.labeling.live import HumanTeacher, LiveSession

    cfg = make_config("nav2d", "hasd", "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000,
                      eval_skills=8, **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16),
                                        "feedback.hidden": (16, 16), "sac.batch_size": 32,
                                        "sac.learning_starts": 600, "feedback.start": 800,
                                        "feedback.frequency": 800, "feedback.sessions": 2, "feedback.queries": 4,
                                        "feedback.max_epochs": 3, "feedback.segment": 10,
                                        "feedback.teacher": "human"})
    group = runner.create_group(cfg, str(tmp_path), "human")
    live = LiveSession(str(tmp_path / "live"), runner.make_trainer(cfg).env.room, annotator="anonymous", env="nav2d")
    stop = threading.Event()
    person = threading.Thread(target=_answer_everything, args=(live, stop), daemon=True)
    person.start()
    try:
        trainer, states = runner.train_group(group, progress=False, human=HumanTeacher(live))
    finally:
        stop.set()
        person.join(5)
        live.close()
    assert int(states.reward.sessions[0]) == 2
    assert int(states.reward.data.count[0]) == 8
    np.testing.assert_array_equal(np.asarray(states.reward.data.label[0, :8]), np.ones(8))  # 'right' = 1
    assert (tmp_path / "live" / "batch_001" / "labels.sqlite").exists()
