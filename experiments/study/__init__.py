"""The study: every controller on every scenario family, one protocol (``fourws compare``,
``fourws evaluate``).

A family (:mod:`experiments.study.family`: the curve, the split-mu curve, the ISO 3888-1
lane change) names its nominal and randomised env ids, its scenario keys, its test-set size,
its default controllers and its plants. Every controller (``box``, ``box-scheduled``,
``box-oracle``, ``2ws``, ``zero-sideslip``, a family's own ``box-lane``, the shipped ``ppo`` /
``sac`` agents of every seed, the path of an SB3 ``.zip`` or of an RLlib run folder) drives,
deterministically, per family and information setting (``family.SETTINGS``): "μ hidden",
the study's primary setting (``observe_mu=False``: the observation's mu entry is the nominal
constant), and "μ told" (the observation holds the road's mu). A controller tuned or trained
in one setting is evaluated in that setting only (``Agent.setting``: an RL agent's is read
from the env arguments it was trained with, so the curve's ``ppo`` / ``sac`` are told-mu and
the ``<algo>-<family>`` agents hidden-mu; ``box-scheduled`` schedules on mu where it is told
and on U alone where it is hidden); the laws that read no mu, and ``box-oracle``, which
keeps full knowledge, are evaluated in both. Every setting drives the same test set:

(a) the nominal scenario: the family's nominal env at its defaults;
(b) the test set: ``n_test`` scenarios of the family's randomised env (whose distribution
    reaches 0.9 mu g), each drawn by the env's own randomisation from a seed
    ``TEST_SEED + j`` (2,000,000 + j; training cars use seeds < 1,000,000, the validation
    set 1,000,000 + j and the scheduled law's tuning scenarios 500,000 + j), taken in seed
    order so that a third lie above 0.75 mu g and the rest at or below
    (``Family.test_set``), saved with their seeds as ``test_scenarios.csv`` (other families:
    ``test_scenarios_<family>.csv``);
(c) with the plants (on in ``compare``), the test set on plants no controller was tuned or
    trained on (``family.PLANT_LABELS``): the CALSPAN tyre instead of the Magic Formula, mass
    and yaw inertia +15 %, and a road whose mu is 20 % below the observed value.

The protocol (:mod:`experiments.study.protocol`), per set:
1. completion: the share of episodes that drive the whole path (no band exit, spin-out or
   lift-off);
2. each controller's own metrics over the scenarios it completes: the task's cost J (the
   mean over the path of w_beta (beta/beta_0)^2 + w_drag max(0, -F_yx)/F_0, the env's
   reward weights), RMS beta, the drag work, max |beta|, max |e_y| and the rear-steer rate
   (RMS of the per-step change of delta_r); the same metrics over the scenarios that every
   controller completes (paired; ``summary.csv``);
3. J of each controller against ``box-scheduled`` and ``box-oracle``, paired over the
   scenarios both complete. Metrics of truncated episodes never enter a figure of merit.
RL rows are mean +/- std (ddof 1) over training seeds of each seed's mean. Every set but
the nominal one is reported per stratum, paired within it: a scenario's peak steady-state
lateral demand U^2 kappa_max / (mu g) at or below, or above, 0.75 (``family.stratum``).

Outputs in ``--out`` (:mod:`experiments.study.report`): ``summary.md`` (per family one plain
paragraph generated from the numbers, then the tables), ``summary.csv``,
``summary_strata.csv``, ``episodes.csv`` (one row per controller, seed, set and episode,
units in the column names), the test scenarios, on the curve ``scan_nominal.csv`` and
``scan_test.csv`` (the constant-gain family) and figures (:mod:`experiments.study.figures`)
``nominal_beta_fyx.png``, ``nominal_paths.png`` (the lateral error inside the course's
band), ``tradeoff.png`` (every controller on the (drag work, RMS beta) plane, with the
curve's constant k1r, k2r = 0, from -0.03 to eq 9's zero-sideslip ratio), each prefixed
``<family>_`` for the other families, and ``frame.png`` (a rendered frame of
``box-scheduled`` on the nominal curve). ``--docs DIR`` also writes ``summary.md`` as a
section of ``DIR/RESULTS.md`` and copies three figures there (``report.write_docs``).

Episodes of one controller run in lockstep (one batched ``predict`` per step over all its
scenarios); the nominal episode runs alone, as ``protocol.nominal_record`` does, so that a
shipped agent's recorded nominal evaluation is reproduced bit for bit. ``box-oracle`` is one
policy per env (it reads its env's scenario), tuned with the same margin rule, starting
again from the other constant-gain laws' gains where one that keeps the rule beats it (so it
bounds them); where no constant gains keep the band and its margin, that scenario is an
oracle failure (``protocol.ORACLE_FAILURE``: not driven, not completed, empty metric cells;
the log names them).

``--workers N`` (default: the CPU count) runs the episodes over N worker processes, or Ray
tasks (``--backend``; :mod:`experiments.parallel`), in chunks (:mod:`experiments.study.plan`):
an RL agent's episodes of one set stay one chunk (a network that SB3's torch forward
computes depends in its last bits on the batch it is computed in), a classical
controller's are cut into blocks of ``plan.BLOCK`` scenarios (its gains are computed row
by row, the same in any batch; tested). The results are assembled in the serial order, and
the files are byte for byte those of ``--workers 1``. Before the episodes, ``box-oracle``'s
tunings of the scenarios not yet tuned run over the same workers.
"""
