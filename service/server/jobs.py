"""Jobs: long work (a vocabulary, move discovery, a dance policy, a gait) run whatever happens to the call that started it.

Each job's parameters and result are kept beside its checkpoint folder (Store.job_record,
Store.job_folder), so a failed, cancelled or interrupted job resumes from its last checkpoint.
"""

from __future__ import annotations

import json
import math
import threading
import time
from concurrent import futures
from pathlib import Path

from service.api import coactive_pb2 as pb
from service.api import coactive_pb2_grpc as rpc
from service.dance.controller import balance_problems
from service.dance.energy import check_energy
from service.executor import Busy, Cancelled
from service.motion.babble import PREFERRED_AXES
from service.motion.gait import ALTERNATION_WEIGHT, DEFAULT_SPARSITY, MAX_JOINT_VELOCITY, GaitError, side_links
from service.server import worker
from service.server.engine import Engine
from service.server.errors import NotFound, Precondition, handled
from service.server.names import shown
from service.server.worker import ServiceOptions

KINDS = {"vocabulary": pb.JOB_KIND_VOCABULARY, "discovery": pb.JOB_KIND_DISCOVERY,
         "dance-policy": pb.JOB_KIND_DANCE_POLICY, "gait": pb.JOB_KIND_GAIT}
METHODS = {pb.DISCOVERY_METHOD_UNSPECIFIED: "gan", pb.DISCOVERY_METHOD_GAN: "gan",
           pb.DISCOVERY_METHOD_RANDOM: "random"}
JOB_STATES = {"queued": pb.JOB_STATE_QUEUED, "running": pb.JOB_STATE_RUNNING, "succeeded": pb.JOB_STATE_SUCCEEDED,
              "failed": pb.JOB_STATE_FAILED, "cancelled": pb.JOB_STATE_CANCELLED,
              "interrupted": pb.JOB_STATE_INTERRUPTED}
ENDED = ("succeeded", "failed", "cancelled", "interrupted")
RESUMABLE = ("failed", "cancelled", "interrupted")
MAX_MOVES = 256
TRAIN_DEFAULTS = {"steps": 50_000, "checkpoint_every": 10_000, "validation_episodes": 2, "validation_beats": 32}
GAIT_DEFAULTS = {"steps": 100_000, "seconds": 20.0}
MAX_GAIT_SPEED = 10.0  # m/s
MAX_GAIT_SECONDS = 120.0
MAX_CLOCK_HZ = 10.0
MAX_VELOCITY_TOLERANCE = 10.0
CLIP_CHUNK = 64 * 1024  # bytes of a clip per GetGaitClip message
PROGRESS_EVERY = 0.2  # seconds between the store writes of a job's progress (its last one is always written)


def job_request(request, options: ServiceOptions) -> tuple[str, dict]:
    """The job kind and its parameters, the server's defaults filled in; bad ones are INVALID_ARGUMENT."""
    kinds = {v: k for k, v in KINDS.items()}
    if request.kind not in kinds:
        raise ValueError(f"unknown job kind {request.kind}; use JOB_KIND_VOCABULARY (babble and move discovery), "
                         "JOB_KIND_DISCOVERY (move discovery by the GAN or random exploration) or "
                         "JOB_KIND_DANCE_POLICY (training the dance controller) or JOB_KIND_GAIT (a gait and its clip)")
    kind = kinds[request.kind]
    if kind == "vocabulary":
        energy = check_energy(request.energy or "calm")
        return kind, ({} if energy == "calm" else {"energy": energy})
    if request.seed < 0:
        raise ValueError(f"seed must be 0 or more, got {request.seed}")
    if kind == "gait":
        return kind, gait_request(request)
    if kind == "discovery":
        if request.method not in METHODS:
            raise ValueError(f"unknown discovery method {request.method}; use DISCOVERY_METHOD_GAN or "
                             "DISCOVERY_METHOD_RANDOM")
        count = request.count or options.moves
        if not 1 <= count <= MAX_MOVES:
            raise ValueError(f"count must be 1 to {MAX_MOVES} moves (0 for the server's {options.moves}), got {count}")
        budget = request.budget or 20 * count
        if budget < 1:
            raise ValueError(f"budget must be a positive number of physics validations (0 for 20 per move), "
                             f"got {budget}")
        return kind, {"method": METHODS[request.method], "count": count, "budget": budget, "seed": request.seed}
    params = {k: getattr(request, k) or v for k, v in TRAIN_DEFAULTS.items()}
    for k in ("steps", "checkpoint_every", "validation_episodes"):
        if params[k] < 1:
            raise ValueError(f"{k} must be at least 1 (0 for {TRAIN_DEFAULTS[k]}), got {params[k]}")
    if params["validation_beats"] not in worker.VALIDATION_LEVELS:
        raise ValueError(f"validation_beats must be 8, 16 or 32 (0 for 32), got {params['validation_beats']}")
    if request.validation_moves < 0:
        raise ValueError(f"validation_moves must be 0 or more, got {request.validation_moves}")
    for name, value, rule in balance_problems(request.balance_guard, request.balance_reflex, request.residual):
        raise ValueError(f"{name} must be {rule}, got {value:g}")
    return kind, {**params, "seed": request.seed, "validation_moves": request.validation_moves,
                  "balance_guard": request.balance_guard, "balance_reflex": request.balance_reflex,
                  "residual": request.residual}


def gait_request(request) -> dict:
    """A gait job's parameters, defaults filled in; ValueError (INVALID_ARGUMENT) naming a bad one."""
    speed, seconds = request.speed, request.seconds or GAIT_DEFAULTS["seconds"]
    if not (0 < speed <= MAX_GAIT_SPEED):
        raise ValueError(f"speed must be a target forward speed of more than 0 and at most {MAX_GAIT_SPEED:g} m/s, "
                         f"got {speed:g}")
    if not (0 < seconds <= MAX_GAIT_SECONDS):
        raise ValueError(f"seconds must be more than 0 and at most {MAX_GAIT_SECONDS:g} (0 for "
                         f"{GAIT_DEFAULTS['seconds']:g}), got {seconds:g}")
    steps = request.steps or GAIT_DEFAULTS["steps"]
    if steps < 1:
        raise ValueError(f"steps must be at least 1 (0 for {GAIT_DEFAULTS['steps']}), got {steps}")
    indices = list(request.coactivations)
    asked = [name for name, given in (("coactivations", bool(indices)), ("top_k", request.top_k != 0),
                                       ("random_k", request.random_k != 0), ("joint_space", request.joint_space),
                                       ("auto_k", request.auto_k != 0))
             if given]
    if len(asked) > 1:
        raise ValueError(f"give one control space, not {' and '.join(asked)}")
    if any(i < 1 for i in indices) or len(set(indices)) != len(indices):
        raise ValueError(f"coactivations must be distinct 1-based indices (1 is the strongest), got {indices}")
    for name in ("top_k", "random_k", "selection_seed", "auto_k"):
        if getattr(request, name) < 0:
            raise ValueError(f"{name} must be 0 or more, got {getattr(request, name)}")
    if not (math.isfinite(request.sparsity) and request.sparsity >= 0):
        raise ValueError(f"sparsity must be 0 or more (0 for {DEFAULT_SPARSITY:g}), got {request.sparsity:g}")
    if request.sparsity and not request.auto_k:
        raise ValueError("sparsity is the cost of an open gate under auto_k; set auto_k too, or leave it 0")
    axis = request.preferred_axis or "character"
    if axis not in PREFERRED_AXES:
        raise ValueError(f"preferred_axis must be one of {', '.join(PREFERRED_AXES)} (empty: character), got {axis!r}")
    alternate = list(request.alternate)
    if alternate and (len(alternate) != 2 or len(set(alternate)) != 2):
        raise ValueError(f"alternate must name two different links (a foot on each side), got {alternate}")
    weight = request.alternation_weight
    if not (math.isfinite(weight) and weight >= 0):
        raise ValueError(f"alternation_weight must be 0 or more (0 for {ALTERNATION_WEIGHT:g}), got {weight:g}")
    if weight and not alternate:
        raise ValueError("alternation_weight weighs the footfalls of alternate; name the two links too, or leave it 0")
    footfalls = {"alternate": alternate, "alternation_weight": weight or ALTERNATION_WEIGHT} if alternate else {}
    clock = request.clock_hz
    if not (math.isfinite(clock) and 0 <= clock <= MAX_CLOCK_HZ):
        raise ValueError(f"clock_hz must be above 0 and at most {MAX_CLOCK_HZ:g} Hz (0 for the character's own), "
                         f"got {clock:g}")
    pattern = [{"coactivation": t.coactivation, "amplitude": t.amplitude, "phase": t.phase} for t in request.pattern]
    for t in pattern:
        if t["coactivation"] < 1 or not (math.isfinite(t["amplitude"]) and abs(t["amplitude"]) <= 1) \
                or not (math.isfinite(t["phase"]) and 0 <= t["phase"] < 1):
            raise ValueError("each pattern term is a 1-based coactivation, an amplitude from -1 to 1 and a phase "
                             f"from 0 up to 1, got {t}")
    if len({t["coactivation"] for t in pattern}) != len(pattern):
        raise ValueError(f"pattern names each coactivation once, got {[t['coactivation'] for t in pattern]}")
    if pattern and request.auto_k:
        raise ValueError("pattern plays on chosen coactivations, and auto_k chooses them only in training; "
                         "give coactivations instead")
    rhythm = {**({"clock_hz": clock} if clock else {}), **({"pattern": pattern} if pattern else {})}
    blow_up = request.max_joint_velocity
    if not (math.isfinite(blow_up) and blow_up >= 0):
        raise ValueError(f"max_joint_velocity must be a positive number of rad/s (0 for the character's own: "
                         f"{MAX_JOINT_VELOCITY:g}, as in babble, for most), got {blow_up:g}")
    rule = {"max_joint_velocity": blow_up} if blow_up else {}
    start = {"start_from": committed_gait(request.start_from)} if request.start_from else {}
    width = request.velocity_tolerance
    if not (math.isfinite(width) and 0 <= width <= MAX_VELOCITY_TOLERANCE):
        raise ValueError(f"velocity_tolerance must be above 0 and at most {MAX_VELOCITY_TOLERANCE:g} (0 for the "
                         f"character's own), got {width:g}")
    tolerance = {"velocity_tolerance": width} if width else {}
    return {**footfalls, **rhythm, **rule, **start, **tolerance, "speed": speed, "preferred_axis": axis, "seconds": seconds, "steps": steps, "seed": request.seed,
            "coactivations": indices,
            "top_k": request.top_k, "random_k": request.random_k, "selection_seed": request.selection_seed,
            "joint_space": request.joint_space, "auto_k": request.auto_k,
            "sparsity": (request.sparsity or DEFAULT_SPARSITY) if request.auto_k else 0.0}


def committed_gait(name: str) -> str:
    """`name` when it is a committed gait's file in policies/gaits; ValueError naming those there otherwise."""
    from service.learning.walking import GAITS  # the gait layer: only a request that names a start loads it

    committed = sorted(p.name for p in GAITS.glob("*.pt"))
    if name not in committed:
        raise ValueError(f"start_from must name a committed gait, a file in policies/gaits ({', '.join(committed)}), "
                         f"got {name!r}")
    return name


def check_gait_space(params: dict, ch) -> None:
    """ValueError when a gait job's control space asks for more than the character's DOFs give, or its
    footfalls name links it does not have."""
    if params.get("start_from") and not params["start_from"].startswith(ch.name + "-"):
        raise ValueError(f"start_from {params['start_from']} is another character's gait; give one of {ch.name}'s "
                         f"(policies/gaits/{ch.name}-*.pt)")
    for name in params.get("alternate", []):
        try:
            side_links(ch, name)
        except GaitError as e:
            raise ValueError(f"alternate: {e}") from None
    dof_count = ch.dof_count
    if params["coactivations"]:
        space = params["coactivations"]
    elif params["joint_space"]:
        space = range(1, dof_count + 1)
    elif params["random_k"]:
        space = None  # drawn in the job, where `walk` names a pattern outside it
    else:
        space = range(1, (params["top_k"] or 4) + 1)
    outside = [t["coactivation"] for t in params.get("pattern", []) if space is not None and t["coactivation"] not in space]
    if outside:
        raise ValueError(f"pattern names {outside}, outside the control space; it plays on the selected coactivations")
    big = [i for i in params["coactivations"] if i > dof_count]
    k = max(params["top_k"], params["random_k"], params.get("auto_k", 0))
    if big or k > dof_count:
        raise ValueError(f"this character has {dof_count} coactivations (one per DOF); got "
                         + (f"coactivations {big}" if big else f"k {k}"))


def job_message(job: dict, record: dict) -> pb.Job:
    """The Job message of a stored job and its record; the result only once it succeeded."""
    request = dict(record.get("request", {}))
    if "method" in request:
        request["method"] = pb.DISCOVERY_METHOD_GAN if request["method"] == "gan" else pb.DISCOVERY_METHOD_RANDOM
    result = record.get("result")
    message = pb.Job(id=job["id"], kind=KINDS[job["kind"]], character=job["character"],
                     state=JOB_STATES[job["state"]], stage=job["stage"], done=job["done"], total=job["total"],
                     message=job["message"], created=job["created"], updated=job["updated"],
                     request=pb.StartJobRequest(kind=KINDS[job["kind"]], character=job["character"], **request))
    if result and job["state"] == "succeeded":
        fields = {k: result[k] for k in ("artifact", "moves", "validations", "steps", "exported_steps",
                                         "validation_bas", "resumed_from") if k in result}
        message.result.CopyFrom(pb.JobResult(**fields, json=json.dumps(result)))
    return message


def job_result(job: dict, out: dict, folder: Path) -> tuple[dict, str]:
    """The stored result of a finished job and its message, from what its worker function returned."""
    if job["kind"] == "discovery":
        message = f"{out['found']} moves by {out['method']} in {out['validations']} physics validations"
        if out["found"] < out["count"]:
            message += f" (of {out['count']} asked; raise the budget for more)"
        if out["resumed_validations"]:
            message += f"; resumed: {out['resumed_validations']} validations from the checkpoint"
        return {**out, "artifact": str(folder), "moves": out["found"],
                "resumed_from": out["resumed_validations"]}, message
    if job["kind"] == "gait":
        m = out["measures"]
        message = (f"{out['policy']['origin']} gait at {out['speed']:g} m/s: mean {m['mean_speed']:.2f} m/s over "
                   f"{out['seconds']:.1f} s, " + ("stayed up" if m["survived"] else f"ended: {m['fall_reason']}")
                   + "; Jobs.GetGaitClip streams the clip")
        resumed = int(out["policy"].get("resumed_from") or 0)
        if resumed:
            message += f"; resumed from the checkpoint of step {resumed}"
        return {**out, "artifact": out["outputs"]["usd"], "steps": int(out["policy"].get("steps") or 0),
                "resumed_from": resumed}, message
    if job["kind"] == "dance-policy":
        message = (f"{out['steps']} steps; exported the checkpoint of step {out['exported_steps']} (validation "
                   f"BAS {out['validation_bas']:.3f}, {out['validation_falls']} falls); Perform dances "
                   f"{job['character']} with it")
        if out["resumed_steps"]:
            message += f"; resumed from the checkpoint of step {out['resumed_steps']}"
        return {**out, "artifact": out["policy"], "resumed_from": out["resumed_steps"]}, message
    message = f"{out['vocabulary_size']} moves{' (cached)' if out['cached'] else ''}"
    resumed = out["resumed"]
    if resumed:
        message += (f"; resumed: {resumed['babble_episodes']} babble episodes from the checkpoint, "
                    f"{resumed['babble_run']} run{', coactivations from the checkpoint' if resumed.get('coactivations') else ''}")
    return {"moves": out["vocabulary_size"], "cached": out["cached"], "resumed": resumed}, message


class Jobs(rpc.JobsServicer):
    """Starting, resuming, watching and cancelling jobs; one queued or running job per character and kind."""

    def __init__(self, engine: Engine):
        self.engine = engine
        self._lock = threading.Lock()

    def _job(self, job_id: str) -> dict:
        job = self.engine.db.job(job_id) if job_id else None
        if job is None:
            raise NotFound(f"no job {shown(job_id)}; list them with Jobs.ListJobs")
        return job

    def _described(self, job: dict) -> pb.Job:
        return job_message(job, self.engine.db.job_record(job["id"]))

    def _message(self, job_id: str) -> pb.Job:
        return self._described(self.engine.db.job(job_id))

    def _running(self, name: str, kind: str) -> list[dict]:
        return [j for j in self.engine.db.jobs()
                if j["character"] == name and j["kind"] == kind and j["state"] in ("queued", "running")]

    @handled
    def StartJob(self, request, context):
        engine = self.engine
        kind, params = job_request(request, engine.options)
        name, _ = engine.resolve(request.character)
        ch = engine.character(name)
        if kind == "gait":
            check_gait_space(params, ch)
        if kind == "dance-policy" and not engine.vocabulary_ready(ch):
            raise Precondition(f"{name} has no move vocabulary yet, and a dance policy trains on it; start a "
                               "JOB_KIND_VOCABULARY job for it (Jobs.StartJob) and wait for it to succeed")
        with self._lock:
            running = self._running(name, kind)
            if running:
                job = running[0]
                if engine.db.job_record(job["id"]).get("request", {}) == params:
                    return self._described(job)
                raise Precondition(f"job {job['id']} ({kind}) of {name} is {job['state']} with other parameters; "
                                   "watch it (Jobs.WatchJob) or cancel it (Jobs.CancelJob) first")
            job = engine.db.add_job(kind, name)
            engine.db.save_job_record(job["id"], {"request": params})
            self._run(job)
        return self._message(job["id"])

    @handled
    def ResumeJob(self, request, context):
        engine = self.engine
        with self._lock:
            job = self._job(request.job_id)
            if job["state"] not in RESUMABLE:
                raise Precondition(f"job {job['id']} is {job['state']}; only an interrupted, cancelled or failed "
                                   "job can be resumed")
            running = self._running(job["character"], job["kind"])
            if running:
                raise Precondition(f"job {running[0]['id']} ({job['kind']}) of {job['character']} is "
                                   f"{running[0]['state']}; watch it instead (Jobs.WatchJob)")
            if job["kind"] == "gait":  # its checkpoints are the gait cache's, keyed on the gait (walking._train)
                message = "resumed: a training of the same gait is taken up from its last checkpoint, if it left one"
            else:
                saved = worker.checkpoint_summary(str(engine.db.job_folder(job["id"])))
                message = f"resumed from the checkpoint: {saved}" if saved else "resumed from the start"
            engine.db.update_job(job["id"], state="queued", message=message)
            self._run(job)
        return self._message(job["id"])

    def _work(self, job: dict) -> tuple:
        """The worker function and its arguments for a job of this kind."""
        engine, folder = self.engine, str(self.engine.db.job_folder(job["id"]))
        source = engine.resolve(job["character"])[1]
        params = engine.db.job_record(job["id"]).get("request", {})
        if job["kind"] == "discovery":
            return (worker.discover_vocabulary, source, params["method"], params["count"], params["budget"],
                    params["seed"], folder)
        if job["kind"] == "dance-policy":
            return worker.train_dance_policy, source, engine.options, params, folder, str(Path(folder) / "policy.pt")
        if job["kind"] == "gait":
            return worker.walk_gait, source, engine.options, params, folder
        return worker.build_vocabulary, source, engine.options, folder, params.get("energy", "calm")

    def _run(self, job: dict) -> None:
        """Hand the job to the executor; its progress goes to the store, at most every PROGRESS_EVERY seconds."""
        engine, last = self.engine, [0.0]

        def progress(stage, done, total):
            now = time.monotonic()
            if now - last[0] > PROGRESS_EVERY or done >= total:
                last[0] = now
                engine.db.update_job(job["id"], state="running", stage=stage, done=done, total=total)

        try:
            task = engine.submit(None, *self._work(job), on_progress=progress)
        except Busy:
            engine.db.update_job(job["id"], state="failed", message="the server was busy; resume it later")
            raise
        engine.tasks[job["id"]] = task
        task.future.add_done_callback(lambda f: self._finished(job, f))

    def _finished(self, job: dict, future) -> None:
        db, job_id = self.engine.db, job["id"]
        self.engine.tasks.pop(job_id, None)
        error = future.exception()
        if error is None:
            try:
                result, message = self._result(job, future.result())
            except Exception as e:  # the job must not stay "running"
                db.update_job(job_id, state="failed", message=f"{type(e).__name__}: {e}")
                return
            db.save_job_record(job_id, {**db.job_record(job_id), "result": result})
            db.update_job(job_id, state="succeeded", message=message)
        elif isinstance(error, Cancelled):
            db.update_job(job_id, state="cancelled", message="cancelled; Jobs.ResumeJob goes on from its "
                                                             "last checkpoint")
        else:
            db.update_job(job_id, state="failed", message=f"{type(error).__name__}: {error}")

    def _result(self, job: dict, out: dict) -> tuple[dict, str]:
        """The stored result and the job's message; a trained policy becomes the character's policy here."""
        if job["kind"] == "dance-policy":
            self.engine.db.install(out["policy"], self.engine.policy_path(self.engine.character(job["character"])))
        return job_result(job, out, self.engine.db.job_folder(job["id"]))

    @handled
    def WatchJob(self, request, context):
        job = self._job(request.job_id)
        last = None
        while context.is_active():
            key = (job["state"], job["stage"], job["done"], job["updated"])
            if key != last:
                last = key
                yield self._described(job)
            if job["state"] in ENDED:
                return
            time.sleep(0.1)
            job = self.engine.db.job(job["id"])

    @handled
    def CancelJob(self, request, context):
        job = self._job(request.job_id)
        task = self.engine.tasks.get(job["id"])
        if job["state"] in ENDED or task is None:
            raise Precondition(f"job {job['id']} has already ended ({job['state']}); nothing to cancel")
        task.cancel()
        try:
            task.future.exception(timeout=10)
        except futures.TimeoutError:
            pass
        deadline = time.monotonic() + 2
        while self.engine.db.job(job["id"])["state"] not in ENDED and time.monotonic() < deadline:
            time.sleep(0.02)
        return self._message(job["id"])

    @handled
    def GetGaitClip(self, request, context):
        job = self._job(request.job_id)
        if job["kind"] != "gait":
            raise Precondition(f"job {job['id']} is a {job['kind']} job; only a JOB_KIND_GAIT job has a clip")
        if job["state"] != "succeeded":
            raise Precondition(f"job {job['id']} is {job['state']}; its clip comes once it has succeeded "
                               "(Jobs.WatchJob)")
        result = self.engine.db.job_record(job["id"])["result"]
        path = Path(result["artifact"])
        if not path.is_file():
            raise NotFound(f"the clip of job {job['id']} is no longer in the store; start the job again")
        data = path.read_bytes()
        for start in range(0, len(data), CLIP_CHUNK):
            yield pb.ClipResponse(usda_chunk=data[start:start + CLIP_CHUNK])
        yield pb.ClipResponse(report_json=json.dumps(result))

    @handled
    def ListJobs(self, request, context):
        return pb.ListJobsResponse(jobs=[self._described(j) for j in self.engine.db.jobs()])

    @handled
    def GetJob(self, request, context):
        return self._message(self._job(request.job_id)["id"])
