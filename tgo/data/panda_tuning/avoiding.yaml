# avoiding demonstrations for `tgo tune` (written by scripts/make_panda_tuning.py, seed 1)
# README: each demonstration was made by the independent demonstrator of
# tgo/experiments/demonstrator.py (not tgo's planner) in its own one-ball scene, from the
# conditional mean of tgo/data/panda_demos.npz at its context (align, smooth 3, 32 waypoints,
# bandwidth 0.1, covariance floor 0.01). Its cost:
#   w_acc ∫|q'' - q''_ref|² dt + w_track ∫|x_e - x_ref|² dt + w_hinge ∫ Σ_u max(0, c - clearance_u)² dt + w_hinge ∫ |joint-limit excess|² dt
# w_acc = 1e-05, w_track = 1, w_hinge continued over [100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0, 100000.0],
# clearance c = 0.08 m, solved by LBFGS; 150 samples over 6.0 s. Details: generator.json.
demonstrations:
  - name: scene_00
    demo: avoid_00.csv
    obstacles: [scene_00.yaml]
    context: [0.5173405926199239, -0.062769073768006, 0.024830847780922566]
    split: train
  - name: scene_01
    demo: avoid_01.csv
    obstacles: [scene_01.yaml]
    context: [0.49427049626710545, 0.023777606987783334, 0.011553330431003022]
    split: heldout
  - name: scene_02
    demo: avoid_02.csv
    obstacles: [scene_02.yaml]
    context: [0.4692034593542242, -0.0886189790676813, 0.01739541680783429]
    split: train
  - name: scene_03
    demo: avoid_03.csv
    obstacles: [scene_03.yaml]
    context: [0.5125872988034887, -0.08735462858261814, 0.030277028103212096]
    split: heldout
  - name: scene_04
    demo: avoid_04.csv
    obstacles: [scene_04.yaml]
    context: [0.5082473352798915, -0.019721787865260076, 0.03144263869320026]
    split: train
  - name: scene_05
    demo: avoid_05.csv
    obstacles: [scene_05.yaml]
    context: [0.47434990273320865, -0.04133566644355668, 0.017811744500133533]
    split: heldout
  - name: scene_06
    demo: avoid_06.csv
    obstacles: [scene_06.yaml]
    context: [0.5058364788229426, -0.0038684128891518094, 0.012871157928893451]
    split: train
  - name: scene_07
    demo: avoid_07.csv
    obstacles: [scene_07.yaml]
    context: [0.47545391487359584, 0.029139589593852044, 0.02094994371339739]
    split: heldout
  - name: scene_08
    demo: avoid_08.csv
    obstacles: [scene_08.yaml]
    context: [0.4471044375436931, 0.0996921384298326, 0.021798311190888285]
    split: train
  - name: scene_09
    demo: avoid_09.csv
    obstacles: [scene_09.yaml]
    context: [0.4883734176354024, -0.008925588125384437, 0.01118061465710152]
    split: heldout
  - name: scene_10
    demo: avoid_10.csv
    obstacles: [scene_10.yaml]
    context: [0.49721146563872426, -0.07234210700190687, 0.02282242406760427]
    split: train
  - name: scene_11
    demo: avoid_11.csv
    obstacles: [scene_11.yaml]
    context: [0.5058638287202382, 0.025991681732572006, 0.0149654944813016]
    split: heldout
  - name: scene_12
    demo: avoid_12.csv
    obstacles: [scene_12.yaml]
    context: [0.48341917497333775, -0.09006418859394763, 0.015978797622459066]
    split: train
  - name: scene_13
    demo: avoid_13.csv
    obstacles: [scene_13.yaml]
    context: [0.5159260437355879, -0.05045908054181479, 0.03503074875759178]
    split: heldout
  - name: scene_14
    demo: avoid_14.csv
    obstacles: [scene_14.yaml]
    context: [0.5095895177014583, -0.04685735902133833, 0.01600283935075398]
    split: train
  - name: scene_15
    demo: avoid_15.csv
    obstacles: [scene_15.yaml]
    context: [0.47308768722021494, -0.06624883311403537, 0.00924821778763576]
    split: heldout
  - name: scene_16
    demo: avoid_16.csv
    obstacles: [scene_16.yaml]
    context: [0.4806972164845959, -0.048769533079482306, 0.028037205219951254]
    split: train
  - name: scene_17
    demo: avoid_17.csv
    obstacles: [scene_17.yaml]
    context: [0.5032883495567749, -0.030877918742031593, 0.01838993160371525]
    split: heldout
  - name: scene_18
    demo: avoid_18.csv
    obstacles: [scene_18.yaml]
    context: [0.48964939356809395, 0.02010895058901846, 0.023201574291236482]
    split: train
  - name: scene_19
    demo: avoid_19.csv
    obstacles: [scene_19.yaml]
    context: [0.5263850575645619, 0.10282153177166842, 0.0036716881012672413]
    split: heldout
  - name: scene_20
    demo: avoid_20.csv
    obstacles: [scene_20.yaml]
    context: [0.5304960533534797, 0.01692525470426018, 0.032510961466959316]
    split: train
  - name: scene_21
    demo: avoid_21.csv
    obstacles: [scene_21.yaml]
    context: [0.5134028859705692, 0.09023849417664895, 0.026546617166537716]
    split: heldout
  - name: scene_22
    demo: avoid_22.csv
    obstacles: [scene_22.yaml]
    context: [0.4549936133636053, 0.005569959656475512, 0.03346434189235756]
    split: train
  - name: scene_23
    demo: avoid_23.csv
    obstacles: [scene_23.yaml]
    context: [0.5034886528614129, 0.008485331188262488, 0.005325503470974943]
    split: heldout
