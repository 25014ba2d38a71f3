# Sadek et al. (1997) 10-storey shear building with 2 building-scale PCA-ATMDs on different modes: a
# mode-1 unit on the roof and a mode-2 unit on floor 9, where mode 2's shape is largest among the
# floors left (roof = 1.00, floor 9 = 0.80, floor 4 = -0.78); each with its own filter for its mode (mode 2:
# a band-pass centred on it, generated_configs.mode_band_pass) and its virtual spring and damper tuned to
# its mode (Table 2's rule). Same total slider mass as
# config/sadek_10storey.yaml. Made by pcatmd_control.config.generated_configs.sadek_atmd_per_floor_parameters(2,
# "modes"); tests/unit/test_tall_building_configs.py holds this file equal to it. docs/several_atmds.md:
# spillover and one unit failed.
/**:
  ros__parameters:
    specimen:
      name: Sadek et al. (1997) 10-storey shear building + 2 PCA-ATMDs (mass ratio 3.54 % on the paper's definition,
        modes 1, 2)
      sample_time_s: 0.005
      building:
        floor_masses_kg: [179000.0, 170000.0, 161000.0, 152000.0, 143000.0, 134000.0, 125000.0, 116000.0, 107000.0,
          98000.0]
        storey_stiffness_n_per_m: [62470000.0, 59260000.0, 56140000.0, 53020000.0, 49910000.0, 46790000.0, 43670000.0,
          40550000.0, 37430000.0, 34310000.0]
        damping_kind: modal
        damping_ratios: [0.05]
      atmds:
        names: [floor10, floor9]
        floor10:
          floor: 10
          target_mode: 1
          slider_mass_kg: 10629.0273171819
          inertial_mass_kg: 531.4513658590951
          stiffness_n_per_m: 105565.38874100857
          damping_n_s_per_m: 4536.764451350062
          filter:
            sos: [0.7302220862291335, -1.460444172458267, 0.7302220862291335, 1.0, -1.9896085488984463, 0.9899413435421688,
              0.00012436314508085738, 0.00024872629016171475, 0.00012436314508085738, 1.0, -1.9747120142939434,
              0.9752663380198685, 0.00026175259358245155, 0.0005235051871649031, 0.00026175259358245155, 1.0, -1.9931192237902764,
              0.9944088817901249, 0.008575780876462687, 0.008575780876462687, 0.0, 1.0, -0.9908283109548471, 0.0]
          limits:
            stroke_m: 1.0
            motor_force_n: 109000.0
        floor9:
          floor: 9
          target_mode: 2
          slider_mass_kg: 10629.0273171819
          inertial_mass_kg: 531.4513658590951
          stiffness_n_per_m: 750710.1397082943
          damping_n_s_per_m: 10316.057121448515
          filter:
            sos: [0.010937360594869328, 0.0, -0.010937360594869328, 1.0, -1.9764082829761709, 0.9781252788102615]
          limits:
            stroke_m: 1.0
            motor_force_n: 109000.0
      design:
        control_weight_R: 6.9e-09
        structure_weight: 0.5
        max_spectral_radius: 0.99995
        response_limits:
          stroke_peak_m: 1.0
          motor_force_peak_n: 109000.0
          peak_factor: 3.0
          ground_psd_m2_s3: 0.035
