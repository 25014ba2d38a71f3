# The 3-ATMD config as it was before the building-scale devices (md + mi = 2 % of the mass split
# 1.40 : 3.73, Table 2's tuning, no hardware limits): kept so the numerics pins of
# tests/unit/test_one_atmd_numbers.py stay pins of the code, not of the config
# (config/sadek_10storey_3atmd.yaml has the building-scale devices now).
# Sadek et al. (1997) 10-storey shear building with 3 PCA-ATMDs of the same total moving mass as
# config/sadek_10storey.yaml (2 % of the building's mass, split equally), in the multi-ATMD list form
# of pcatmd_control.config.atmd_config (specimen.atmds.names + one block per ATMD, each with its own filter).
# Placement (pcatmd_control.design.placement, strategy "first_mode"): all tuned to mode 1 (80 % of the
# effective mass) on the 3 floors of largest mode-1 amplitude; each tuned like Table 2 (frequency
# ratio 1.0, damping ratio 0.2 on its md + mi); filters designed by pcatmd_control.filter.filter_design.
# tests/unit/test_tall_building_configs.py holds this file equal to what those functions give.
# Read by pcatmd_control.multi_specimen (design, simulate, experiment: one node set per ATMD, each
# node given atmd:=<name>); it takes no stroke/force limits (specimen.atmd.limits is one-ATMD only).
/**:
  ros__parameters:
    specimen:
      name: "Sadek et al. (1997) 10-storey shear building + 3 PCA-ATMDs (2 % mass in total, mode 1)"
      sample_time_s: 0.005
      building:
        floor_masses_kg: [179000.0, 170000.0, 161000.0, 152000.0, 143000.0, 134000.0, 125000.0, 116000.0, 107000.0, 98000.0]
        storey_stiffness_n_per_m: [62470000.0, 59260000.0, 56140000.0, 53020000.0, 49910000.0, 46790000.0, 43670000.0, 40550000.0, 37430000.0, 34310000.0]
        damping_kind: "modal"
        damping_ratios: [0.05]                            # 5 % in every mode (Sadek et al.)
      atmds:
        names: ["floor10", "floor9", "floor8"]
        floor10:
          floor: 10                                # mode-1 amplitude 1.000 (roof = 1)
          target_mode: 1
          slider_mass_kg: 2519.818063677713
          inertial_mass_kg: 6713.5152696556215
          stiffness_n_per_m: 91263.56029888903
          damping_n_s_per_m: 11611.489988292864
          filter:
            # designed for mode 1: HP 0.5822 Hz, LP top pair 1.1448 Hz
            sos: [0.7302220862291636, -1.4604441724583272, 0.7302220862291636, 1.0, -1.9896085488984459, 0.9899413435421683,
                  0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939436, 0.9752663380198687,
                  0.0002617525935824515, 0.000523505187164903, 0.0002617525935824515, 1.0, -1.9931192237902764, 0.9944088817901249,
                  0.008575780876462335, 0.008575780876462335, 0.0, 1.0, -0.9908283109548471, 0.0]
        floor9:
          floor: 9                                 # mode-1 amplitude 0.972 (roof = 1)
          target_mode: 1
          slider_mass_kg: 2519.818063677713
          inertial_mass_kg: 6713.5152696556215
          stiffness_n_per_m: 91263.56029888903
          damping_n_s_per_m: 11611.489988292864
          filter:
            # designed for mode 1: HP 0.5822 Hz, LP top pair 1.1448 Hz
            sos: [0.7302220862291636, -1.4604441724583272, 0.7302220862291636, 1.0, -1.9896085488984459, 0.9899413435421683,
                  0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939436, 0.9752663380198687,
                  0.0002617525935824515, 0.000523505187164903, 0.0002617525935824515, 1.0, -1.9931192237902764, 0.9944088817901249,
                  0.008575780876462335, 0.008575780876462335, 0.0, 1.0, -0.9908283109548471, 0.0]
        floor8:
          floor: 8                                 # mode-1 amplitude 0.918 (roof = 1)
          target_mode: 1
          slider_mass_kg: 2519.818063677713
          inertial_mass_kg: 6713.5152696556215
          stiffness_n_per_m: 91263.56029888903
          damping_n_s_per_m: 11611.489988292864
          filter:
            # designed for mode 1: HP 0.5822 Hz, LP top pair 1.1448 Hz
            sos: [0.7302220862291636, -1.4604441724583272, 0.7302220862291636, 1.0, -1.9896085488984459, 0.9899413435421683,
                  0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939436, 0.9752663380198687,
                  0.0002617525935824515, 0.000523505187164903, 0.0002617525935824515, 1.0, -1.9931192237902764, 0.9944088817901249,
                  0.008575780876462335, 0.008575780876462335, 0.0, 1.0, -0.9908283109548471, 0.0]
      design:
        control_weight_R: 6.9e-09     # Sec. 4.5's 1.5e-4 scaled by the mass ratio 63.85 kg / 1385 t
        structure_weight: 0.5
        max_spectral_radius: 0.99995
        # design.response_limits (pcatmd_control.design.response_limits, docs/design.md): without them J of
        # Sec. 4.5 keeps falling as the velocity loops stiffen and the design ends with metres of stroke
        # and forces near 1 MN that raise the lower floors' peaks (README, tall section). Limits:
        #   stroke_peak_m 1.0: the upper end of the ±0.5-1 m stroke a building-scale ATMD of this size
        #     can be given (an engineering choice, not a published figure for this building);
        #   force_peak_n 27000.0: an actuator that can accelerate its moving mass md + mi = 9233 kg at
        #     about 0.3 g (27164 N, rounded down);
        #   ground_psd_m2_s3 0.035: the design excitation, white ground acceleration with the largest of
        #     the seven records' strong-motion one-sided PSDs (as `--record all` scales them; mean over
        #     0.3-0.8 Hz, the 5-95 % Arias-intensity part of the record: hwa048 0.035, the others
        #     0.0019-0.0051 m²/s³), so the limits are set against the strongest record's mode-1 input;
        #   peak_factor 3.0: Davenport's (1964) peak factor for about 60 zero crossings (a 1 Hz force
        #     over 60 s); conservative for the 0.5 Hz stroke.
        response_limits:
          stroke_peak_m: 1.0
          force_peak_n: 27000.0
          peak_factor: 3.0
          ground_psd_m2_s3: 0.035
