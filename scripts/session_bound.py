#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""What an encoder that reads only how the face moves about its session's mean can reach on a recording.

A session-normalized encoder (`hmdtrack train --session-normalization`) sees each image minus its
session's mean image: how the face moves, not where it rests. Grant it the deviation of z from the
session's mean exactly, and the one thing it cannot know, the session's mean z, at the training
recordings' mean z (what such an encoder's regression falls back on). Its prediction is then
z_t − m + z̄_train, m the session's mean z: over the whole session ("whole", as training standardizes a
recording) or over the frames up to t ("causal", as the runtime does). This prints r2 of that
prediction on each recording, scored as `hmdtrack eval` scores (NMSE over z's dimensions, each by its
variance in the recording): an upper bound for any encoder of this design, however well it reads the
images. It needs only the recordings' ground-truth z (models/README.md, session 14).

With --parameters it also prints what each facial parameter is worth to z: r2 of the simulator's
avatar map (sim/avatar.py) of the true expression with that one parameter held at the training
recordings' mean, the others exact — what an encoder that reads everything but that parameter can
reach (models/README.md, session 15). It needs groundtruth/expression.csv as well.

With --unread NAME... it also prints the session bound for an encoder that reads the deviations of every
facial parameter but those: z of the expression with them held at the training recordings' mean, minus
that z's session mean, plus the training recordings' mean z (models/README.md, session 19: vergence,
a turn of each eye by under a degree, which no encoder here has read).

With --referenced NAME... it also prints the bound for an encoder whose session reference gives those facial
parameters outright (a neutral hold: their values at rest are known, so the encoder reads them, not their
deviations), the others read as deviations from the session's running mean plus the training recordings'
mean — in expression space (the avatar map of the expression so read) beside the same figure with nothing
referenced, to compare like with like (models/README.md, session 22: the eyes' parameters referenced). With
--median as well, the other parameters are read as deviations from the session's running *median* plus the mean
of the training recordings' medians (models/README.md, session 27: a face that rests most of the time is nearer
its median than its mean).

  .venv/bin/python scripts/session_bound.py --train TRAIN_SYN... --recording EVAL... [--parameters]
                                            [--unread vergence ...] [--referenced gaze_yaw ... [--median]]
"""

import argparse
import json

import hmdtrack
import numpy as np
from hmdtrack_models.evaluate import running_mean, scores, z_r2_one_parameter_replaced
from hmdtrack_models.sim.avatar import AvatarCode
from hmdtrack_models.sim.expression import INDEX


def ground_truth(path: str, table: str) -> np.ndarray:
    reader = hmdtrack.RecordingReader(path)
    if not reader.has_groundtruth(f"{table}.csv"):
        raise SystemExit(f"{path}: no groundtruth/{table}.csv")
    return reader.read_groundtruth(table)[2].astype(np.float64)


def ground_truth_z(path: str) -> np.ndarray:
    return ground_truth(path, "z")


def r2(z: np.ndarray, prediction: np.ndarray) -> float:
    """As hmdtrack eval scores (hmdtrack_models.evaluate.scores)."""
    return scores(z, prediction)["r2"]


def bounds(z: np.ndarray, offset: np.ndarray, warmup: int = 0, read: np.ndarray | None = None) -> dict:
    """r2 of read − m + offset with m read's whole-recording mean and with its running mean, `read` the z
    whose deviations the encoder reads (z itself unless given); `warmup`: the causal figure also without the
    first frames (what the first seconds of a session cost)."""
    read = z if read is None else read
    causal = read - running_mean(read) + offset
    out = {"whole": r2(z, read - read.mean(axis=0) + offset), "causal": r2(z, causal)}
    if 0 < warmup < len(z):
        out[f"causal_after_{warmup}_frames"] = r2(z[warmup:], causal[warmup:])
    return out


def unread_bounds(expression: np.ndarray, held: np.ndarray, unread: list[str], offset: np.ndarray,
                  warmup: int = 0) -> dict:
    """`bounds` for an encoder blind to the parameters `unread`: the truth is z of `expression` [N, P], what
    it reads z of the expression with those columns at `held` [P]."""
    avatar = AvatarCode()
    blind = expression.copy()
    for name in unread:
        blind[:, INDEX[name]] = held[INDEX[name]]
    return bounds(avatar(expression), offset, warmup, read=avatar(blind))


def running_median(x: np.ndarray) -> np.ndarray:
    """Row t: the median of rows 0..t."""
    return np.stack([np.median(x[:t + 1], axis=0) for t in range(len(x))])


def referenced_bounds(expression: np.ndarray, held: np.ndarray, referenced: list[str], unread: list[str] = (),
                      centre=running_mean) -> dict:
    """Causal r2, in expression space, of an encoder that reads the parameters `referenced` outright and every
    other one as its deviation from the session's running mean (or `centre`, running_median) plus `held` (the
    training recordings' mean expression [P], or their medians' mean), the parameters `unread` at `held`; beside it
    the same with nothing referenced."""
    avatar = AvatarCode()
    z = avatar(expression)
    deviations = expression - centre(expression) + held
    read = deviations.copy()
    for name in referenced:
        read[:, INDEX[name]] = expression[:, INDEX[name]]
    for name in unread:
        read[:, INDEX[name]] = deviations[:, INDEX[name]] = held[INDEX[name]]
    return {"causal_referenced": r2(z, avatar(read)), "causal_expression_space": r2(z, avatar(deviations))}


def parameter_r2(expression: np.ndarray, held: np.ndarray) -> dict:
    """r2 of z = avatar(s) against avatar(s with one parameter at `held`'s value, the rest exact), for each
    facial parameter: what not reading it costs z (1 − r2). expression [N, P], held [P]."""
    return z_r2_one_parameter_replaced(expression, held)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", nargs="+", required=True, help="training recordings with z (their mean z is the offset)")
    ap.add_argument("--recording", nargs="+", required=True, help="recordings to bound")
    ap.add_argument("--warmup", type=int, default=150, help="also the causal bound without this many first frames")
    ap.add_argument("--parameters", action="store_true",
                    help="also r2 with each facial parameter held at the training recordings' mean")
    ap.add_argument("--unread", nargs="+", default=[], metavar="NAME", choices=sorted(INDEX),
                    help="also the bound with these facial parameters unread (held at the training recordings' mean)")
    ap.add_argument("--referenced", nargs="+", default=[], metavar="NAME", choices=sorted(INDEX),
                    help="also the bound with these facial parameters given by a session reference (read outright)")
    ap.add_argument("--median", action="store_true",
                    help="with --referenced: the other parameters' deviations from the session's running median")
    args = ap.parse_args()
    offset = np.concatenate([ground_truth_z(p) for p in args.train]).mean(axis=0)
    report = {p: {k: round(v, 4) for k, v in bounds(ground_truth_z(p), offset, args.warmup).items()}
              for p in args.recording}
    if args.median and not args.referenced:
        ap.error("--median needs --referenced")
    if args.parameters or args.unread or args.referenced:
        training = [ground_truth(p, "expression") for p in args.train]
        held = np.concatenate(training).mean(axis=0)
        medians = np.mean([np.median(e, axis=0) for e in training], axis=0) if args.median else None
        for p in args.recording:
            expression = ground_truth(p, "expression")
            if args.referenced:
                unread = f"_{'_'.join(args.unread)}_unread" if args.unread else ""
                ref = referenced_bounds(expression, held, args.referenced, args.unread)
                report[p].update({f"{k}{unread}": round(v, 4) for k, v in ref.items()})
                if args.median:
                    ref = referenced_bounds(expression, medians, args.referenced, args.unread, running_median)
                    report[p][f"causal_referenced_median{unread}"] = round(ref["causal_referenced"], 4)
            if args.unread and not args.referenced:
                blind = unread_bounds(expression, held, args.unread, offset, args.warmup)
                report[p].update({f"{k}_{'_'.join(args.unread)}_unread": round(v, 4) for k, v in blind.items()})
            if args.parameters:
                report[p].update({f"{k}_held": round(v, 4) for k, v in parameter_r2(expression, held).items()})
    keys = next(iter(report.values())).keys()
    report["mean"] = {k: round(float(np.mean([r[k] for r in report.values()])), 4) for k in keys}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
