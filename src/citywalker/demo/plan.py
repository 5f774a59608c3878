"""What a demo run makes, at which size: the scale presets and the folder layout under the output root.

One `DemoPlan` fixes every size of the run (minutes of video, clips, model width, epochs, episodes); it is saved
as `<out>/plan.yaml` on the first run and a later run into the same folder must ask for the same plan, so the
outputs on disk always belong together. `--hours` changes the hours of web video of a preset, and the other sizes
that follow from it (expert clips, epochs) stay those of the preset.

Why these sizes: efficientnet-lite0 encodes 15–20 frames/s per core on a 2-core CPU, so the web videos are thinned
to the label rate (1 Hz) before encoding, expert clips are recorded at 1 Hz poses, and the CPU scales use a small
transformer (the paper's 16 × 768 configuration is for GPUs: `large`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from citywalker.config import ConfigError, from_dict, save_config, to_dict
from citywalker.provenance import diff_settings

SCALES = ("tiny", "small", "medium", "large")


@dataclass
class VideoPlan:
    """The synthetic "web" videos (`citywalker sim record-walks`).

    Attributes:
        hours: total hours of video, walking and driving together.
        driving_fraction: share of the videos recorded from a car instead of a walker.
        clip_minutes: length of each recorded video (a fresh city, light and crowd each).
        width / height / fps: frame size and rate of the videos.
        seed: seed of the recordings.
    """

    hours: float = 0.25
    driving_fraction: float = 0.2
    clip_minutes: float = 1.5
    width: int = 640
    height: int = 360
    fps: int = 5
    seed: int = 0


@dataclass
class LabelPlan:
    """Labeling the videos with visual odometry (`citywalker label`).

    Attributes:
        backend: VO backend (`opencv` runs on any CPU).
        vo_params: backend parameters (`citywalker label --vo-param`); the defaults of `opencv` are tuned
            for 640 × 360 frames, the size of the videos here (at 320 × 180 its scale drifts badly).
        pose_rate_hz: rate of the VO poses (the paper ran DPVO at 5 Hz).
        label_rate_hz: rate of the training labels; the labelled poses are thinned to it before encoding.
    """

    backend: str = "opencv"
    vo_params: dict[str, Any] = field(default_factory=dict)
    pose_rate_hz: float = 5.0
    label_rate_hz: float = 1.0


@dataclass
class ExpertPlan:
    """Expert robot runs for fine-tuning and the held-out test set (`citywalker sim record-expert`, twice).

    The fine-tuning runs (train and val splits) and the test runs are two recordings with their own seeds, so the
    test routes are in cities fine-tuning never saw, and each recording cycles through the six route scenarios
    (one recording split at random could leave a scenario almost out of the train split).

    Attributes:
        train_clips / val_clips / test_clips: routes recorded for each split (scenarios cycled).
        width / height: the robot camera's frames (the closed-loop robot's camera: 320 × 240, 0.5 m high).
        fps: frame rate of the expert videos.
        pose_hz: rate of the expert poses (= the label rate: only those frames are encoded).
        seed / test_seed: seeds of the fine-tuning and of the test recording.
        train_scenarios: route kinds cycled over the fine-tuning runs: every other one a detour, crossings and
            crowds twice per cycle, so fine-tuning sees more of what the straight-to-target floor fails at (a
            detour route holds only one swerve of a few seconds). The test runs cycle through the six kinds once
            each.
        push_every_s / push_m: pushes off the path in the fine-tuning runs (mean seconds between them, largest
            sideways push; `ExpertJob`, DART-style noise injection): the expert never leaves its path, so without
            them the data has no example of getting back onto it. Never in the test runs.
        clearance_m: the expert's gap to static obstacles (`ExpertJob`): the policy learns a little less than the
            expert's swerve, so the expert must leave it a margin round a construction zone.
        stop_clips / stop_seed / stop_scenarios: a third recording (`<out>/expert-stop/`, train split) that
            fine-tuning reads when `TrainPlan.stop_head` is on, its route kinds cycled, its crossings reaching their
            light anywhere in its cycle (`citywalker sim record-expert --crossing-arrival any`): the other runs'
            crossings are timed to meet red, so a curb in view predicts "stand" there and the stop head learns the
            curb, not the lamp; these arrive at green too and walk on. The detours among them walk past the red
            stripes of construction barriers, where a head reading lit colours otherwise stood for good, and keep
            the swerve round them a large share of fine-tuning (36 % of the small scale's runs, 50 % in the first
            recording alone; with crossings only 20 %, and the policy got round 1 of 6 construction zones).
            How many: with 144 at the small scale the head stood through the green until the time ran out on
            6–8 of 18 crossing routes in two unseen cities, with 288 on 3.
        The measurements behind these choices: docs/demo.md, "Measured".
    """

    train_clips: int = 60
    val_clips: int = 2
    test_clips: int = 10
    width: int = 320
    height: int = 240
    fps: int = 5
    pose_hz: float = 1.0
    seed: int = 1
    test_seed: int = 2
    train_scenarios: tuple[str, ...] = (
        "forward",
        "detour",
        "crossing",
        "detour",
        "crowd",
        "detour",
        "left",
        "detour",
        "crossing",
        "detour",
        "crowd",
        "detour",
        "right",
        "detour",
    )
    push_every_s: float = 10.0
    push_m: float = 1.2
    clearance_m: float = 0.8
    stop_clips: int = 288
    stop_seed: int = 3
    stop_scenarios: tuple[str, ...] = ("crossing", "crossing", "detour")


@dataclass
class TrainPlan:
    """Pre-training on the pseudo-labelled videos, then fine-tuning on the expert train split.

    Attributes:
        width / depth / heads / ff_dim: size of the transformer.
        pretrain_epochs / finetune_epochs: epochs of each phase.
        pretrain_lr / finetune_lr: peak learning rates (cosine schedule).
        batch_size: samples per step.
        stride: label steps between training windows (1 = every window; targets are drawn anew each epoch).
        heading_aug_prob / heading_aug_deg: the samples' heading augmentation (target and future rotated
            together, `SampleConfig`): without it the policy learns to ignore its target and drives straight past
            corners in closed loop. `finetune_heading_aug_deg` is the fine-tuning's largest rotation (smaller ones
            left it driving on past right-hand corners). `finetune_heading_aug_max_steps`: only fine-tuning draws
            whose target lies at most this many steps ahead are rotated — the runtime's sub-goal distances —, since
            rotating far targets too teaches the policy to turn early towards a target past a corner.
        finetune_target_noise_std: Gaussian noise on the fine-tuning targets (step units, `SampleConfig`), as a
            GPS error moves the robot's target: the policy learns its place on the walk from the images.
        route_target_prob: share of fine-tuning draws whose target lies on the run's route, not on its walked
            path (`SampleConfig`): the closed-loop robot heads for route waypoints, and only such samples show a
            swerve round a construction zone while the target stays on the route line.
        encoder: the frozen image encoder. `efficientnet-lite0-mid` (block 10 on a 3 × 6 grid) keeps where on
            the walk the camera stands (mid-level edges: curb, walls), which a globally pooled last layer loses;
            `-colours` adds where lit red, amber and green are in the frame, which those features hardly hold.
        stop_head: fine-tuning adds the learned stop head (`ModelConfig.stop_head`), trained on the expert runs'
            stop labels (standing at a red light, from their annotations) and on the `ExpertPlan.stop_clips`
            runs, with weight `stop_loss`, its rare positives weighted `stop_pos_weight`; the runtime stands while
            it says so.
        The measurements behind each choice: docs/demo.md, "Measured".
    """

    width: int = 128
    depth: int = 4
    heads: int = 4
    ff_dim: int = 512
    pretrain_epochs: int = 40
    finetune_epochs: int = 25
    pretrain_lr: float = 5e-4
    finetune_lr: float = 3e-4
    batch_size: int = 32
    stride: int = 1
    heading_aug_prob: float = 0.5
    heading_aug_deg: float = 25.0
    finetune_heading_aug_deg: float = 60.0
    finetune_heading_aug_max_steps: int | None = 10
    finetune_target_noise_std: float = 1.0
    route_target_prob: float = 1.0
    encoder: str = "efficientnet-lite0-mid-colours"
    stop_head: bool = True
    stop_loss: float = 1.0
    stop_pos_weight: float = 5.0


@dataclass
class ClosedLoopPlan:
    """Closed-loop trials in the simulator (`citywalker closed-loop`).

    Attributes:
        scenarios: route kinds to run (the paper's forward / left / right, and crossings, detours, crowds).
        episodes: episodes per scenario, for every method.
        gps_sigma_m: GPS noise levels (σ of the white noise, metres); 0 is a perfect GPS.
        city_seed: the closed-loop city (never seen in training).
        cruise_speed_mps: the robot's cruise speed; ÷ the policy's label rate = its step length.
        plan_hz: how often the policy re-plans (each plan encodes one frame).
        max_time_s: seconds per episode (0 = the simulator's rule: 30 s + route length / 0.4 m/s).
    """

    scenarios: tuple[str, ...] = ("forward", "left", "right", "crossing", "detour", "crowd")
    episodes: int = 3
    gps_sigma_m: tuple[float, ...] = (0.0, 2.5)
    city_seed: int = 777
    cruise_speed_mps: float = 1.0
    plan_hz: float = 2.0
    max_time_s: float = 0.0


@dataclass
class BaselinePlan:
    """The field's baselines (GNM, ViNT, NoMaD) trained on the same data as CityWalker: pre-trained on the
    pseudo-labelled videos (zero-shot), fine-tuned on the expert runs, scored offline on goal images and driven
    in closed loop on a topological map of each route.

    Their networks train from raw images (three EfficientNet-B0 / MobileNetV2 encoders per sample, ~50–200×
    a CityWalker step on cached features on this CPU), so the CPU scales size them down: smaller frames, fewer
    attention layers, a subsample of the windows, a few epochs, fewer closed-loop episodes than the policy. The
    architectures and losses stay the reference's.

    Attributes:
        families: which to run (`gnm`, `vint`, `nomad`); () leaves the baselines out.
        image_size: (width, height) of every family's frames (the reference: 85×64 GNM / ViNT, 96×96 NoMaD).
        attention_layers: ViNT's and NoMaD's transformer layers (the reference's 4).
        pretrain_epochs / finetune_epochs: epochs of each phase.
        batch_size: samples per step.
        stride: label steps between training windows (goals are drawn anew each epoch).
        lr: peak learning rate of both phases.
        closed_loop_families: the families driven in closed loop (each plan compares the frames with up to 9
            map nodes).
        closed_loop_episodes: episodes per scenario and GPS level of each of them.
        closed_loop_plan_hz: their re-plan rate.
        closed_loop_max_time_s: seconds per episode of theirs (0 = the policy's: `closed_loop.max_time_s`).
    """

    families: tuple[str, ...] = ("gnm", "vint", "nomad")
    image_size: tuple[int, int] = (64, 48)
    attention_layers: int = 2
    pretrain_epochs: int = 2
    finetune_epochs: int = 2
    batch_size: int = 16
    stride: int = 8
    lr: float = 3e-4
    closed_loop_families: tuple[str, ...] = ("gnm", "vint", "nomad")
    closed_loop_episodes: int = 1
    closed_loop_plan_hz: float = 1.0
    closed_loop_max_time_s: float = 0.0


@dataclass
class DemoPlan:
    """Every size of one demo run (see the module docstring)."""

    scale: str = "small"
    video: VideoPlan = field(default_factory=VideoPlan)
    label: LabelPlan = field(default_factory=LabelPlan)
    expert: ExpertPlan = field(default_factory=ExpertPlan)
    train: TrainPlan = field(default_factory=TrainPlan)
    closed_loop: ClosedLoopPlan = field(default_factory=ClosedLoopPlan)
    baselines: BaselinePlan = field(default_factory=BaselinePlan)
    workers: int = 2
    """processes for the parallel stages (recording, labeling, encoding, closed loop)"""
    engine: Literal["local", "ray"] = "local"
    """how labeling and encoding run: `workers` local processes, or Ray tasks (a cluster when RAY_ADDRESS is set)"""
    threads: int = 1
    """torch threads of the demo's own process (training, evaluation; 0 = torch's default). The CPU scales use
    one: this model's small operations ran 8× slower with two threads on a busy 2-core machine."""

    @property
    def stop_runs(self) -> bool:
        """Whether the run records the `ExpertPlan.stop_clips` runs (only fine-tuning with the stop head reads them)."""
        return self.train.stop_head and self.expert.stop_clips > 0

    def validate(self) -> None:
        if self.video.hours <= 0:
            raise ConfigError("video.hours must be > 0")
        if self.expert.train_clips < 1 or self.expert.test_clips < 1:
            raise ConfigError("expert.train_clips and expert.test_clips must be ≥ 1")
        if self.workers < 1:
            raise ConfigError("workers must be ≥ 1")
        bad = [
            f
            for f in (*self.baselines.families, *self.baselines.closed_loop_families)
            if f not in ("gnm", "vint", "nomad")
        ]
        if bad or not set(self.baselines.closed_loop_families) <= set(self.baselines.families):
            raise ConfigError(f"baselines: families are gnm, vint, nomad, and closed-loop ones among them; got {bad}")


def preset(scale: str) -> DemoPlan:
    """The plan of a named scale: tiny (CI, ≤ 3 min), small (default, ~55 min on 2 CPU cores), medium, large (GPU)."""
    if scale not in SCALES:
        raise ConfigError(f"unknown scale {scale!r}; choose from {', '.join(SCALES)}")
    if scale == "tiny":
        return DemoPlan(
            scale=scale,
            video=VideoPlan(hours=2.0 / 60, driving_fraction=0.34, clip_minutes=0.67),
            expert=ExpertPlan(train_clips=4, val_clips=0, test_clips=2, stop_clips=1),
            train=TrainPlan(width=64, depth=2, heads=4, ff_dim=128, pretrain_epochs=3, finetune_epochs=3),
            closed_loop=ClosedLoopPlan(scenarios=("forward", "left", "right"), episodes=1, gps_sigma_m=(0.0, 2.5)),
            baselines=BaselinePlan(
                image_size=(32, 32),
                attention_layers=1,
                pretrain_epochs=1,
                finetune_epochs=1,
                stride=20,
                closed_loop_families=("vint",),
                closed_loop_max_time_s=30.0,
            ),
        )
    if scale == "small":
        return DemoPlan(scale=scale)
    if scale == "medium":
        return DemoPlan(
            scale=scale,
            video=VideoPlan(hours=1.0, clip_minutes=3.0),
            expert=ExpertPlan(train_clips=48, val_clips=4, test_clips=16),
            train=TrainPlan(width=256, depth=6, heads=8, ff_dim=1024, pretrain_epochs=20, finetune_epochs=20),
            closed_loop=ClosedLoopPlan(episodes=6),
            baselines=BaselinePlan(image_size=(85, 64), attention_layers=4, stride=4, closed_loop_episodes=2),
        )
    return DemoPlan(
        scale=scale,
        video=VideoPlan(hours=10.0, clip_minutes=10.0, width=640, height=360, fps=30),
        expert=ExpertPlan(train_clips=240, val_clips=20, test_clips=80, fps=15, stop_clips=1152),
        train=TrainPlan(
            width=768,
            depth=16,
            heads=8,
            ff_dim=3072,
            pretrain_epochs=10,
            finetune_epochs=10,
            pretrain_lr=2e-4,
            finetune_lr=5e-5,
            batch_size=32,
        ),
        closed_loop=ClosedLoopPlan(episodes=20, gps_sigma_m=(0.0, 2.5, 5.0)),
        baselines=BaselinePlan(
            image_size=(85, 64),
            attention_layers=4,
            pretrain_epochs=10,
            finetune_epochs=10,
            batch_size=64,
            stride=1,
            lr=5e-4,
            closed_loop_episodes=20,
            closed_loop_plan_hz=4.0,
        ),
        workers=8,
        threads=0,
    )


def make_plan(scale: str = "small", hours: float | None = None, workers: int | None = None) -> DemoPlan:
    """A preset with the command line's changes (`--hours`, `--workers`)."""
    plan = preset(scale)
    if hours is not None:
        plan.video.hours = float(hours)
    if workers is not None:
        plan.workers = int(workers)
    plan.validate()
    return plan


@dataclass(frozen=True)
class Layout:
    """Where each stage writes, under the output root."""

    root: Path

    @property
    def plan(self) -> Path:
        return self.root / "plan.yaml"

    @property
    def stages(self) -> Path:
        """One `<stage>.json` per finished stage: its summary; its presence means the stage is complete."""
        return self.root / "stages"

    @property
    def walks(self) -> Path:
        """record-walks output: videos/, gt/, annotations/, meta/."""
        return self.root / "walks"

    @property
    def web(self) -> Path:
        """The labelled videos (VO poses at the pose rate)."""
        return self.root / "web"

    @property
    def web_labels(self) -> Path:
        """The labelled videos thinned to the label rate: what the feature cache and pre-training read."""
        return self.root / "web-1hz"

    @property
    def expert(self) -> Path:
        """The fine-tuning runs (train and val splits)."""
        return self.root / "expert"

    @property
    def expert_stop(self) -> Path:
        """The crossing runs that meet their lights anywhere in the cycle (fine-tuning of the stop head)."""
        return self.root / "expert-stop"

    @property
    def expert_test(self) -> Path:
        """The held-out test runs."""
        return self.root / "expert-test"

    @property
    def configs(self) -> Path:
        return self.root / "configs"

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    def run(self, name: str) -> Path:
        return self.runs / name

    def checkpoint(self, name: str) -> Path:
        return self.runs / name / "last.ckpt"

    @property
    def closed_loop_baselines(self) -> Path:
        """The baselines' closed-loop trials (their own episode count)."""
        return self.root / "closed-loop-baselines"

    @property
    def offline(self) -> Path:
        return self.root / "eval"

    @property
    def closed_loop(self) -> Path:
        return self.root / "closed-loop"

    @property
    def report(self) -> Path:
        return self.root / "report.md"


def load_or_save_plan(layout: Layout, plan: DemoPlan) -> DemoPlan:
    """Save the plan in a new output folder; in an existing one, refuse a different plan (mixed outputs)."""
    import yaml

    if layout.plan.exists():
        try:
            old = from_dict(DemoPlan, yaml.safe_load(layout.plan.read_text()) or {}, str(layout.plan))
        except (OSError, yaml.YAMLError, ConfigError) as e:
            raise ConfigError(f"{layout.plan}: cannot read the saved plan ({e}); remove it or pick --out") from e
        if to_dict(old) != to_dict(plan):
            diff = diff_settings(to_dict(old), to_dict(plan))
            raise ConfigError(
                f"{layout.root} holds a run of another plan ({'; '.join(diff[:4])}); "
                "use another --out, or the same --scale/--hours as before"
            )
        return old
    layout.root.mkdir(parents=True, exist_ok=True)
    save_config(plan, layout.plan)
    return plan
