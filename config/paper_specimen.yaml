# The paper's specimen: NCREE 3-storey steel shear frame with a ball-screw PCA-ATMD on the roof.
# Sources: Tables 1-3 of the paper (shared/paper/pca-atmd-mdof.txt); filter row b7/a7 restored
# and the sections factored as in shared/REFERENCE.md §3. Usable as a ROS 2 --params-file: the
# `/**` key hands these parameters to every pcatmd node.
/**:
  ros__parameters:
    specimen:
      name: "NCREE 3-storey shear frame + roof PCA-ATMD (Lai et al., Tables 1-3)"
      sample_time_s: 0.005
      building:
        floor_masses_kg: [16.97, 12.95, 33.93]            # 1st, 2nd, 3rd (top) floor
        storey_stiffness_n_per_m: [24231.9, 7013.6, 7455.8]
        damping_kind: "modal"                             # modal | rayleigh
        damping_ratios: [0.003, 0.003, 0.003]
      atmd:
        floor: 3
        slider_mass_kg: 1.40                              # md
        inertial_mass_kg: 3.73                            # mi (rotating parts)
        stiffness_n_per_m: 413.865                        # kd, virtual spring (Table 2 as printed)
        damping_n_s_per_m: 18.436                         # cd, virtual damper (Table 2 as printed)
        limits:
          # What the slider hardware can do; a run beyond either is flagged in every report.
          # The paper prints no travel for its ball-screw guide: 0.2185 m is the largest stroke
          # it ran (Table 5, HWA048, 21.85 cm), so a larger one is beyond what it has shown.
          stroke_m: 0.2185
          # Motor force at rated power, F = P / v_rated: 400 W AC servo (Sec. 4.2) through the
          # 40 mm-lead ball screw (Sec. 4.2) at 3000 rpm (v_rated = 0.04 m x 50 rev/s = 2 m/s;
          # the rated speed is not printed: 3000 rpm is the usual rating of a 400 W servo).
          # It bounds the motor's whole force: active force + virtual spring + damper.
          motor_force_n: 200.0
      filter:
        # Second-order sections [b0 b1 b2 1 a1 a2] x 4 (the last one first-order), flattened
        # because ROS parameters hold only 1-D arrays. Product = b0(1-z^-1)^2(1+z^-1)^5 over
        # HP(z)·LP(z) of REFERENCE §3; `pcatmd design` prints the direct form it implies.
        sos: [0.5483555253451511, -1.0967110506903022, 0.5483555253451511, 1.0, -1.97337288, 0.97538188,
              0.0018941470246052385, 0.003788294049210477, 0.0018941470246052385, 1.0, -1.8982709062687544, 0.906495562888808,
              0.004414080598886782, 0.008828161197773564, 0.004414080598886782, 1.0, -1.9587202281509608, 0.9783340950633519,
              0.03854508808413769, 0.03854508808413769, 0.0, 1.0, -0.9644799455802896, 0.0]
      design:
        control_weight_R: 1.5e-4                          # Sec. 4.5
        structure_weight: 0.5                             # Q = 0.5·ks on x_s, 0.5·ms on ẋ_s
        max_spectral_radius: 0.99995                      # stability margin the design keeps
        robustness:                                       # margins of the default (robust) design
          Ga_scale: 2.0                                   # stable for Ga x [0, 2] (6 dB), ga fixed
          ga_scale: 1.25                                  # stable for ga x [0, 1.25], Ga fixed
          storey_stiffness_pct: 10.0                      # error set: each storey stiffness ±10 %
          floor_mass_pct: 10.0                            # each floor mass ±10 %
          atmd_stiffness_pct: 10.0                        # ATMD kd ±10 %
          atmd_damping_pct: 10.0                          # ATMD cd ±10 %
          atmd_mass_pct: 5.0                              # ATMD md and mi together ±5 %
          max_corners: 512                                # corners checked (2^9 = 512: all of them)
          random_samples: 128                             # + uniform random models, seeded
          seed: 0
          command_delay_samples: 2                        # stable with the command held 0..2 extra samples
    gains:
      Ga: 420.7233                                        # paper, Sec. 4.5 (N·s/m)
      ga: 0.9026                                          # paper, Sec. 4.5 (s)
