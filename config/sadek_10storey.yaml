# Sadek et al. (1997) 10-storey shear building with one building-scale PCA-ATMD on the roof, tuned to mode 1.
# Building: pcatmd_control/pcatmd_control/data/buildings/sadek_1997_10storey/ (numbers + provenance);
# tests/unit/test_bundled_building.py holds this file equal to them. ATMD: the device of
# pcatmd_control.config.generated_configs.tall_devices (its docstring says why): slider mass md = 21.26 t, the
# paper's mass ratio on the paper's definition (md over the roof-normalised modal mass of mode 1, 600.5 t:
# 3.54 %, Table 2), 1.5 % of the building's mass; rotating inertia of the linear drive mi = 0.05 md (an
# engineering estimate, no published figure); tuned to mode 1 by Warburton's closed form for that mass
# ratio (f/f1 0.957, damping ratio 0.093 on md + mi; Table 2's 1.0 / 0.2 over-damps a device whose mass
# absorbs, and the design then finds no positive gains). tests/unit/test_tall_building_configs.py holds the
# ATMD equal to tall_devices. Filter: designed for mode 1 by pcatmd_control.filter.filter_design (defaults);
# delete `filter:` to have the loader design it. Usable as a ROS 2 --params-file (`/**`).
/**:
  ros__parameters:
    specimen:
      name: "Sadek et al. (1997) 10-storey shear building + roof PCA-ATMD (mass ratio 3.54 % on the paper's definition, mode 1)"
      sample_time_s: 0.005
      building:
        floor_masses_kg: [179000.0, 170000.0, 161000.0, 152000.0, 143000.0, 134000.0, 125000.0, 116000.0, 107000.0, 98000.0]
        storey_stiffness_n_per_m: [62470000.0, 59260000.0, 56140000.0, 53020000.0, 49910000.0, 46790000.0, 43670000.0, 40550000.0, 37430000.0, 34310000.0]
        damping_kind: "modal"
        damping_ratios: [0.05]                            # 5 % in every mode (Sadek et al.)
      atmd:
        floor: 10
        slider_mass_kg: 21258.0546343638
        inertial_mass_kg: 1062.9027317181901
        stiffness_n_per_m: 202152.6940490228
        damping_n_s_per_m: 12476.459093764235
        limits:
          # What the device can do; a run beyond either is flagged (! and exit 4), the stroke
          # interlock trips at 90 % of stroke_m, the motor saturates at motor_force_n.
          #   stroke_m 1.0: the upper end of the ±0.5-1 m stroke a building-scale ATMD of this size
          #     can be given (an engineering choice, not a published figure for this building);
          #   motor_force_n 218000.0: an actuator that can accelerate its moving mass md + mi = 22321 kg
          #     at 1 g (218896 N, rounded down): the motor's whole force u + kd*s + cd*v. The virtual
          #     spring alone needs kd * 1 m = 202 kN at full stroke, so less could not hold the stroke
          #     limit (generated_configs.TALL_ACTUATOR_G).
          stroke_m: 1.0
          motor_force_n: 218000.0
      filter:
        # HP 0.5822 Hz, LP top pair 1.1448 Hz: mode 1 +2.96 deg, mode 2
        # -351.38 deg, largest gain at modes 3-10 0.0073.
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
        # and forces near 1 MN that raise the lower floors' peaks (README, tall section). The device's
        # limits above as constraints of the design:
        #   stroke_peak_m 1.0 and motor_force_peak_n 218000.0: atmd.limits (the motor's whole force
        #     u + kd*s + cd*v, not only u: the virtual spring and damper are the motor's too);
        #   ground_psd_m2_s3 0.035: the design excitation, white ground acceleration with the largest of
        #     the seven records' strong-motion one-sided PSDs (as `--record all` scales them; mean over
        #     0.3-0.8 Hz, the 5-95 % Arias-intensity part of the record: hwa048 0.035, the others
        #     0.0019-0.0051 m²/s³), so the limits are set against the strongest record's mode-1 input;
        #   peak_factor 3.0: Davenport's (1964) peak factor for about 60 zero crossings (a 1 Hz force
        #     over 60 s); conservative for the 0.5 Hz stroke.
        response_limits:
          stroke_peak_m: 1.0
          motor_force_peak_n: 218000.0
          peak_factor: 3.0
          ground_psd_m2_s3: 0.035
