# The frontier's training variants (benchmarks/frontier.py on dubins6d; benchmarks/quad_seeds.py trains the same
# names on quadrotor13d), read and checked by benchmarks.harness.variants.load_variants.
#
# A variant is a method and `madr train --set FIELD=VALUE` overrides on top of the budget's preset;
# `FIELD=Nx` scales the preset's value (integers rounded, at least 1). A name is the run directory's
# (runs/frontier/<budget>/<name>_seed<seed>) and the records' `variant` in benchmarks/frontier/results.json:
# never rename one. The order is the table's. Each option alone against the default, then together.
# "band": boundary collocation (train.collocation=boundary); "focus": that plus near-boundary MPC starts and
# hinge labels (mpc.start_states=boundary, mpc.label_loss=hinge); "near": the starts without the hinge.

variants:
  - name: vanilla
    method: vanilla
    overrides: []
    description: DeepReach's PDE loss, the preset as it is.
  - name: vanilla-band
    method: vanilla
    overrides: [train.collocation=boundary]
    description: >
      Boundary collocation alone: half of each PDE batch stays uniform, the rest is drawn towards
      V_theta = 0 (weight exp(-|V_theta| / collocation_band)).
  - name: madr
    method: madr
    overrides: []
    description: MADR (PDE loss and MPC labels of both perspectives), the preset as it is.
  - name: madr-starts
    method: madr
    overrides: [mpc.start_states=boundary]
    description: >
      MPC start states drawn near the boundary like the boundary collocation (mpc.start_states), alone.
  - name: madr-hinge
    method: madr
    overrides: [mpc.label_loss=hinge]
    description: >
      Hinge labels alone (mpc.label_loss): a control label bounds V from above, a disturbance label from below;
      only the violated side is penalised.
  - name: madr-band
    method: madr
    overrides: [train.collocation=boundary]
    description: Boundary collocation alone, on MADR.
  - name: madr-focus
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge]
    description: The three focus options together; compared with vanilla-band, the vanilla with the same collocation.
  - name: madr-focus-split
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge, mpc.dataset_size=2x,
                mpc.samples=0.5x]
    description: >
      MPC budget split at equal MPC work (starts x samples x iterations): twice the starts, half the samples.
  - name: vanilla-band-lfeat
    method: vanilla
    overrides: [train.collocation=boundary, model.boundary_feature=true]
    description: >
      l(x) as one more network input (model.boundary_feature), for the walls' kinks in (V - l) / tau.
  - name: madr-focus-lfeat
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge,
                model.boundary_feature=true]
    description: >
      l(x) as one more network input (model.boundary_feature), for the walls' kinks in (V - l) / tau.
  - name: madr-near-lfeat
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, model.boundary_feature=true]
    description: >
      madr-focus-lfeat with the paper's regression of the labels instead of the hinge.
  - name: vanilla-band-lfeat-margin
    method: vanilla
    overrides: [train.collocation=boundary, model.boundary_feature=true, train.time_margin=0.25]
    description: >
      PDE times-to-go up to 1.25 T, so that tau = T is inside the trained interval (train.time_margin).
  - name: madr-focus-lfeat-margin
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge,
                model.boundary_feature=true, train.time_margin=0.25]
    description: >
      PDE times-to-go up to 1.25 T, so that tau = T is inside the trained interval (train.time_margin).
  - name: madr-focus-lfeat-margin-h3s
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge,
                model.boundary_feature=true, train.time_margin=0.25, mpc.horizon_steps=30, mpc.dt=0.1]
    description: >
      MPC rollouts as long as the game (30 steps of 0.1 s = T = 3 s instead of 10 of 0.05 s): no label
      bootstraps V_theta as cost to go. Tested hypothesis: no gain; a 30-step search finds worse labels than a
      10-step one plus the cost to go (benchmarks/frontier/label_horizon.md).
  - name: madr-focus-lfeat-margin-search
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge,
                model.boundary_feature=true, train.time_margin=0.25, mpc.samples=2x, mpc.iterations=2x,
                mpc.dataset_size=0.25x]
    description: >
      The same MPC work (starts x samples x iterations) as a stronger search from fewer starts: N 2x, K 2x,
      starts / 4. At N 50, K 5 the control labels of a trained network lie below its disturbance labels on
      average (benchmarks/label_horizon.py), an inverted bracket for the hinge.
  - name: madr-near-lfeat-margin-search
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, model.boundary_feature=true,
                train.time_margin=0.25, mpc.samples=2x, mpc.iterations=2x, mpc.dataset_size=0.25x]
    description: >
      That search with the paper's regression instead of the hinge: with the stronger search the labels of a
      trained network are nearly unbiased on both sides (label_horizon_search.md), and a one-sided bound at
      each label state leaves V free on its other side.
  - name: madr-focus-lfeat-margin-rel
    method: madr
    overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge,
                model.boundary_feature=true, train.time_margin=0.25, model.reduction_feature=true]
    description: >
      The system's reduced state as more network inputs (model.reduction_feature; Dubins: the pursuer's pose
      in the evader's frame, in which the wall-free part of the value lives exactly). At the medium budget: the
      shipped `focus` preset (tests/test_focus.py).
  - name: vanilla-band-lfeat-margin-rel
    method: vanilla
    overrides: [train.collocation=boundary, model.boundary_feature=true, train.time_margin=0.25,
                model.reduction_feature=true]
    description: >
      The system's reduced state as more network inputs (model.reduction_feature), on vanilla.

# The claims the table tests (Δ safe IOU and its standard error; capture rates likewise), each variant
# against a baseline, most against the vanilla with the same collocation.
comparisons:
  - {variant: madr-focus, against: vanilla-band}
  - {variant: madr, against: vanilla}
  - {variant: vanilla-band, against: vanilla}
  - {variant: madr-starts, against: madr}
  - {variant: madr-hinge, against: madr}
  - {variant: madr-band, against: madr}
  - {variant: madr-focus, against: madr}
  - {variant: madr-focus-split, against: madr-focus}
  - {variant: vanilla-band-lfeat, against: vanilla-band}
  - {variant: madr-focus-lfeat, against: madr-focus}
  - {variant: madr-focus-lfeat, against: vanilla-band-lfeat}
  - {variant: madr-near-lfeat, against: vanilla-band-lfeat}
  - {variant: madr-near-lfeat, against: madr-focus-lfeat}
  - {variant: madr-focus-lfeat-margin, against: madr-focus-lfeat}
  - {variant: vanilla-band-lfeat-margin, against: vanilla-band-lfeat}
  - {variant: madr-focus-lfeat-margin, against: vanilla-band-lfeat-margin}
  - {variant: madr-focus-lfeat-margin-h3s, against: madr-focus-lfeat-margin}
  - {variant: madr-focus-lfeat-margin-h3s, against: vanilla-band-lfeat-margin}
  - {variant: madr-focus-lfeat-margin-search, against: madr-focus-lfeat-margin}
  - {variant: madr-focus-lfeat-margin-search, against: vanilla-band-lfeat-margin}
  - {variant: madr-near-lfeat-margin-search, against: madr-focus-lfeat-margin-search}
  - {variant: madr-near-lfeat-margin-search, against: vanilla-band-lfeat-margin}
  - {variant: madr-focus-lfeat-margin-rel, against: madr-focus-lfeat-margin}
  - {variant: vanilla-band-lfeat-margin-rel, against: vanilla-band-lfeat-margin}
  - {variant: madr-focus-lfeat-margin-rel, against: vanilla-band-lfeat-margin-rel}
