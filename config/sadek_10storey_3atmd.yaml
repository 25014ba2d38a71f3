# Sadek et al. (1997) 10-storey shear building with 3 building-scale PCA-ATMDs of the same total slider
# mass as config/sadek_10storey.yaml (split equally), in the multi-ATMD list form of
# pcatmd_control.config.atmd_config (specimen.atmds.names + one block per ATMD, each with its own filter and limits).
# Made by pcatmd_control.config.generated_configs.sadek_atmd_per_floor_parameters(3) (its docstring: the device,
# the mass ratio on the paper's definition, the limits and why); tests/unit/test_tall_building_configs.py
# holds this file equal to it. Placement "first_mode": all on mode 1, on the 3 floors of largest mode-1
# amplitude. design.response_limits (docs/design.md): the stroke and the motor's whole force u + kd*s + cd*v
# as constraints of the design, under white ground acceleration G0 = 0.035 m^2/s^3 (the largest of the seven
# records' strong-motion PSDs, hwa048) with Davenport's peak factor 3.
/**:
  ros__parameters:
    specimen:
      name: Sadek et al. (1997) 10-storey shear building + 3 PCA-ATMDs (mass ratio 3.54 % on the paper's definition,
        mode 1)
      sample_time_s: 0.005
      building:
        floor_masses_kg: [179000.0, 170000.0, 161000.0, 152000.0, 143000.0, 134000.0, 125000.0, 116000.0, 107000.0,
          98000.0]
        storey_stiffness_n_per_m: [62470000.0, 59260000.0, 56140000.0, 53020000.0, 49910000.0, 46790000.0, 43670000.0,
          40550000.0, 37430000.0, 34310000.0]
        damping_kind: modal
        damping_ratios: [0.05]
      atmds:
        names: [floor10, floor9, floor8]
        floor10:
          floor: 10
          target_mode: 1
          slider_mass_kg: 7086.0182114546005
          inertial_mass_kg: 354.30091057273006
          stiffness_n_per_m: 71411.99725895296
          damping_n_s_per_m: 2492.9781354967026
          filter:
            sos: [0.7302220862291335, -1.460444172458267, 0.7302220862291335, 1.0, -1.9896085488984463, 0.9899413435421688,
              0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939434,
              0.9752663380198685, 0.00026175259358245155, 0.0005235051871649031, 0.00026175259358245155, 1.0, -1.9931192237902764,
              0.9944088817901249, 0.008575780876462687, 0.008575780876462687, 0.0, 1.0, -0.9908283109548471, 0.0]
          limits:
            stroke_m: 1.0
            motor_force_n: 72000.0
        floor9:
          floor: 9
          target_mode: 1
          slider_mass_kg: 7086.0182114546005
          inertial_mass_kg: 354.30091057273006
          stiffness_n_per_m: 71528.43506560252
          damping_n_s_per_m: 2425.15673484554
          filter:
            sos: [0.7302220862291335, -1.460444172458267, 0.7302220862291335, 1.0, -1.9896085488984463, 0.9899413435421688,
              0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939434,
              0.9752663380198685, 0.00026175259358245155, 0.0005235051871649031, 0.00026175259358245155, 1.0, -1.9931192237902764,
              0.9944088817901249, 0.008575780876462687, 0.008575780876462687, 0.0, 1.0, -0.9908283109548471, 0.0]
          limits:
            stroke_m: 1.0
            motor_force_n: 72000.0
        floor8:
          floor: 8
          target_mode: 1
          slider_mass_kg: 7086.0182114546005
          inertial_mass_kg: 354.30091057273006
          stiffness_n_per_m: 71739.92881813801
          damping_n_s_per_m: 2296.4424343370188
          filter:
            sos: [0.7302220862291335, -1.460444172458267, 0.7302220862291335, 1.0, -1.9896085488984463, 0.9899413435421688,
              0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939434,
              0.9752663380198685, 0.00026175259358245155, 0.0005235051871649031, 0.00026175259358245155, 1.0, -1.9931192237902764,
              0.9944088817901249, 0.008575780876462687, 0.008575780876462687, 0.0, 1.0, -0.9908283109548471, 0.0]
          limits:
            stroke_m: 1.0
            motor_force_n: 72000.0
      design:
        control_weight_R: 6.9e-09
        structure_weight: 0.5
        max_spectral_radius: 0.99995
        response_limits:
          stroke_peak_m: 1.0
          motor_force_peak_n: 72000.0
          peak_factor: 3.0
          ground_psd_m2_s3: 0.035
