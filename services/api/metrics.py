"""Prometheus text exposition (format 0.0.4), gathered from the live agents and simulators."""

from __future__ import annotations

from typing import Any, Iterable

from services.api.control import ControlPlane


def _escape(value: Any) -> str:
    return str(value).replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _family(name: str, kind: str, help_text: str, samples: Iterable[tuple[dict[str, Any], float]]) -> list[str]:
    lines = [f"# HELP {name} {help_text}", f"# TYPE {name} {kind}"]
    for labels, value in samples:
        label_text = ",".join(f'{k}="{_escape(v)}"' for k, v in labels.items())
        lines.append(f"{name}{{{label_text}}} {float(value):g}" if label_text else f"{name} {float(value):g}")
    return lines


def render_metrics(control: ControlPlane) -> str:
    agents, sims = control.agent_status(), control.sim_status()
    tasks = [(a["agent_id"], t) for a in agents for t in a["tasks"]]
    # a simulated robot runs in its simulator's mode (GET /tasks says the same)
    sim_modes = {(w.get("task_id"), w.get("robot_id")): w.get("mode") for s in sims for w in s.get("robots", [])}
    drops = [({"service": "agent", "instance": a["agent_id"], "reason": d["reason"], "robot": d["robot"]}, d["count"])
             for a in agents for d in a["drops"]]
    drops += [({"service": "sim", "instance": s["sim_id"], "reason": d["reason"], "robot": d["robot"]}, d["count"])
              for s in sims for d in s["drops"]]

    def per_task(field: str) -> list[tuple[dict[str, Any], float]]:
        return [({"task": t["id"], "kind": t["kind"], "robot": t["robot_id"], "agent": agent}, t[field] or 0)
                for agent, t in tasks]

    lines: list[str] = []
    lines += _family("enact_up", "gauge", "1 for each live service", [({"service": "control"}, 1)]
                     + [({"service": "agent", "instance": a["agent_id"]}, 1) for a in agents]
                     + [({"service": "sim", "instance": s["sim_id"]}, 1) for s in sims])
    lines += _family("enact_dropped_messages_total", "counter", "Malformed or unroutable messages dropped, per reason", drops)
    lines += _family("enact_task_steps_total", "counter", "Learning steps (transitions) per task", per_task("steps"))
    lines += _family("enact_task_episodes_total", "counter", "Finished episodes per task", per_task("episodes"))
    lines += _family("enact_task_successes_total", "counter", "Successful episodes per task", per_task("successes"))
    lines += _family("enact_task_truncated_episodes_total", "counter", "Episodes ended by time limit or robot loss",
                     per_task("truncated_episodes"))
    lines += _family("enact_task_failed_episodes_total", "counter", "Episodes terminated without success",
                     per_task("failed_episodes"))
    lines += _family("enact_task_training_success_rate", "gauge",
                     "Success share of the last 100 training episodes (exploring training policy)",
                     per_task("training_success_rate"))
    lines += _family("enact_task_greedy_success_rate", "gauge",
                     "Success share of the last evaluation episodes (test policy, learning off)",
                     [sample for sample, (_, t) in zip(per_task("greedy_success_rate"), tasks)
                      if t["greedy_success_rate"] is not None])
    lines += _family("enact_task_executed_other_total", "counter", "Real-time steps learned with an older command "
                     "the robot executed than the last one sent",
                     [(sample, t.get("executed_other", 0)) for (sample, _), (_, t) in zip(per_task("steps"), tasks)])
    lines += _family("enact_task_realtime", "gauge", "1 for a task whose robot steps in real time, 0 in lockstep",
                     [({"task": t["id"]}, 1 if sim_modes.get((t["id"], t["robot_id"]), t.get("mode")) == "realtime" else 0)
                      for _, t in tasks])
    lines += _family("enact_task_learning", "gauge", "1 while learning is on",
                     [({"task": t["id"]}, 1 if t["state"] == "learning" else 0) for _, t in tasks])
    lines += _family("enact_task_diverged", "gauge", "1 once a non-finite value stopped learning (last good "
                     "weights restored)", [({"task": t["id"]}, 1 if t["state"] == "diverged" else 0) for _, t in tasks])
    lines += _family("enact_http_requests_total", "counter", "HTTP requests by route and status",
                     [({"method": m, "route": r, "status": s}, n) for (m, r, s), n in sorted(control.http_requests.items())])
    return "\n".join(lines) + "\n"
