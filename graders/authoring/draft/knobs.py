"""What `draft predict` may sweep: the metrics it reads and the knobs it turns, as data.

A knob is one change to the exercise configuration of the reference (`--toy-only` at 50
denoising steps, width 64). For each metric it may ask about, a knob carries three mechanisms
written by a person: why the metric would fall, why it would rise, why it would not really
move. The generator measures which one happened; it never invents an explanation, it only picks
the one the numbers support and fills in the numbers. Metrics are listed per knob in the order
they are asked about: the first one that qualifies becomes the question.
"""

from __future__ import annotations

import dataclasses

from graders.metadata import TOY_ARGV, TOY_CONFIG, TOY_TEXT

# The exercise configuration, toy only (graders.metadata, its one definition): the base run of
# every sweep.
BASE_ARGV, BASE_CONFIG, BASE_TEXT = TOY_ARGV, TOY_CONFIG, TOY_TEXT


@dataclasses.dataclass(frozen=True)
class Metric:
    key: str           # the metrics.json key (one of graders.predict.runs.REQUIRED_METRICS)
    name: str          # how a choice names it
    description: str   # how the prompt names it
    floor: float       # the smallest change worth calling real, whatever the seed noise
    falls: str         # the verb for a negative change
    rises: str         # the verb for a positive change


METRICS = {m.key: m for m in (
    Metric("toy_diffusion_ring_hit", "ring_hit",
           "ring_hit, the share of the 2000 diffusion samples that land within 0.2 of the unit "
           "circle", 0.05, "falls", "rises"),
    Metric("toy_final_loss", "the final training loss",
           "the diffusion model's final training loss (the mean squared error of its noise "
           "prediction over the last 100 batches)", 0.02, "falls", "rises"),
    Metric("toy_diffusion_mean_radius", "the diffusion samples' mean radius",
           "the mean distance of the 2000 diffusion samples from the centre (the ring has "
           "radius 1)", 0.05, "shrinks", "grows"),
    Metric("toy_regress_mean_radius", "the regression samples' mean radius",
           "the mean distance of the regression baseline's 2000 samples from the centre (the "
           "ring has radius 1)", 0.05, "shrinks", "grows"),
)}


@dataclasses.dataclass(frozen=True)
class Mechanisms:
    """Three stated mechanisms for one metric: the outcome of each is measured, not assumed."""
    falls: str
    rises: str
    none: str


@dataclasses.dataclass(frozen=True)
class Knob:
    name: str                          # --knob NAME; also the changed run's name
    title: str                         # "Predict, then run: <title>"
    flags: tuple[str, ...]             # appended to BASE_ARGV (a later flag wins in argparse)
    config: dict                       # what metrics.json's config then says differently
    change: str                        # the prompt's sentence on what the second run changes
    hint: str
    asks: dict[str, Mechanisms]        # metric key -> mechanisms, in the order asked

    @property
    def flag_text(self) -> str:
        return " ".join(self.flags)


KNOBS = {k.name: k for k in (
    Knob("few_steps", "fifty denoising steps or two", ("--break", "few_steps"),
         {"break_mode": "few_steps", "denoising_steps": 2},
         "it uses `--break few_steps`, which trains and samples the diffusion model with 2 "
         "denoising steps instead of 50",
         "The first reverse step starts from pure noise. How far towards a clean point can "
         "one of two steps go?",
         {"toy_diffusion_ring_hit": Mechanisms(
             "each of the two big reverse steps lands on the denoiser's averaged guess of a "
             "clean point, and an average of ring points lies inside the ring",
             "fewer steps inject less sampling noise along the way, so more samples stay on "
             "the ring",
             "the network and the data are the same; the number of steps only changes how "
             "long sampling takes")}),
    Knob("wrong_schedule", "a noise schedule that never reaches noise",
         ("--break", "wrong_schedule"), {"break_mode": "wrong_schedule"},
         "it uses `--break wrong_schedule`: the cosine schedule is replaced by betas rising "
         "linearly from 1e-6 to 1e-4, so even at the last step alpha-bar stays close to 1 and "
         "the data are never drowned in noise (sampling still starts from pure Gaussian "
         "noise)",
         "Compare the noisiest input the denoiser sees in training with the input it gets at "
         "the first step of sampling.",
         {"toy_diffusion_ring_hit": Mechanisms(
             "the denoiser was only ever trained on ring points with a whisper of noise on "
             "them, yet sampling starts from pure Gaussian noise, far from anything it has "
             "seen; there it has not learned where to go, and the samples end up off the ring",
             "smaller betas add less noise at each step, so the reverse chain has less to "
             "undo and more samples land on the ring",
             "the sampler still takes all 50 steps from noise to data and the network has "
             "learned the ring either way, so the schedule makes no real difference"),
          "toy_final_loss": Mechanisms(
             "less noise makes each training example an easier denoising problem, so the "
             "error falls",
             "each training input is a ring point moved by a few hundredths at most, no more "
             "than the ring's own jitter, so the added noise cannot be told apart from the "
             "data; the best prediction is then close to zero, whose squared error is the "
             "noise's variance, 1",
             "the loss measures how well the network predicts the noise it is given; the "
             "schedule only sets how much noise that is, so the loss stays about the same")}),
    Knob("narrow", "a denoiser a quarter as wide", ("--model_dim", "16"), {"model_dim": 16},
         "it uses `--model_dim 16`: the denoiser (and the regression baseline) has 16 hidden "
         "units per layer instead of 64",
         "The denoiser must point every nearby point of the plane at a thin ring, differently "
         "at every noise level. How much does that take?",
         {"toy_diffusion_ring_hit": Mechanisms(
             "16 units are too few to shape the sharp noise-prediction field that pulls points "
             "onto a thin ring from every side at every noise level; the samples come out "
             "blurred around the ring",
             "a smaller network overfits the 2000 training points less, so its samples "
             "spread more cleanly over the ring",
             "the ring is a simple curve and 16 units are plenty to describe it, so the width "
             "makes no real difference"),
          "toy_final_loss": Mechanisms(
             "a smaller network is easier to optimise in the same 2000 steps, so its error "
             "ends lower",
             "a narrower network cannot fit the noise-prediction function as closely, so its "
             "error settles higher",
             "the loss is dominated by the noise no network can predict, so the width makes "
             "no real difference")}),
    Knob("wide", "a regression twice as wide", ("--model_dim", "128"), {"model_dim": 128},
         "it uses `--model_dim 128`: the regression baseline (and the denoiser) has 128 hidden "
         "units instead of 64",
         "Ask what the regression's input tells it about which ring point to produce.",
         {"toy_regress_mean_radius": Mechanisms(
             "a wider network averages its outputs more smoothly, so the samples pull even "
             "further into the centre",
             "twice the width gives the regression the capacity to map its noise onto the "
             "ring, so its samples move outwards",
             "the regression's input says nothing about which ring point to produce, so "
             "whatever its width the squared error is lowest at the ring's mean, the centre"),
          "toy_diffusion_ring_hit": Mechanisms(
             "a wider denoiser is harder to train in the same 2000 steps, so fewer samples "
             "reach the ring",
             "a wider denoiser fits the noise-prediction field more sharply, so more samples "
             "land on the ring",
             "64 units already draw the ring crisply, so doubling them changes little")}),
    Knob("fewer_steps", "fifty denoising steps or ten", ("--denoising_steps", "10"),
         {"denoising_steps": 10},
         "it uses `--denoising_steps 10`: the diffusion model is trained and sampled with 10 "
         "steps instead of 50",
         "Ten steps still span the whole schedule from data to noise; what changes per step?",
         {"toy_final_loss": Mechanisms(
             "with ten steps the network only needs to handle ten noise levels, an easier "
             "function to fit, so its error falls",
             "each of the ten steps spans a wider range of noise, so the prediction is harder "
             "and the error rises",
             "the loss averages over noise levels spread over the same range either way, so "
             "it stays about the same"),
          "toy_diffusion_ring_hit": Mechanisms(
             "ten larger reverse steps each land nearer the denoiser's averaged guess, which "
             "lies inside the ring, so fewer samples reach it",
             "ten steps inject less sampling noise than fifty, so more samples land on the "
             "ring",
             "ten steps are already enough to walk from noise to the ring, so the count makes "
             "no real difference")}),
    Knob("more_steps", "fifty denoising steps or two hundred", ("--denoising_steps", "200"),
         {"denoising_steps": 200},
         "it uses `--denoising_steps 200`: the diffusion model is trained and sampled with 200 "
         "steps instead of 50",
         "Is fifty steps already enough to walk from noise to the ring?",
         {"toy_diffusion_ring_hit": Mechanisms(
             "two hundred steps inject more sampling noise along the way, so fewer samples "
             "stay on the ring",
             "smaller reverse steps follow the denoising path more faithfully, so more "
             "samples land on the ring",
             "fifty steps already walk the samples onto the ring, so four times as many add "
             "nothing the metric can see")}),
)}
