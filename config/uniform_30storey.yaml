# A uniform 30-storey shear frame for the scale benchmark (pcatmd benchmark design):
# made by pcatmd_control.config.generated_configs.uniform_frame_parameters(30); tests/cli/test_design_scale.py
# holds this file equal to it.
/**:
  ros__parameters:
    specimen:
      name: uniform 30-storey shear frame (30 kg, 4e5 N/m per storey) + roof PCA-ATMD (2 % mass, mode 1)
      sample_time_s: 0.005
      building:
        floor_masses_kg: [30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0,
          30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0]
        storey_stiffness_n_per_m: [400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0,
          400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0,
          400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0, 400000.0]
        damping_kind: modal
        damping_ratios: [0.02]
      atmd:
        floor: 30
        slider_mass_kg: 4.912280701754385
        inertial_mass_kg: 13.087719298245615
        stiffness_n_per_m: 636.4368552814262
        damping_n_s_per_m: 42.812826853765536
      filter:
        sos: [0.6132857559693018, -1.2265715119386036, 0.6132857559693018, 1.0, -1.9814019317153815, 0.9824222644056895,
          0.0005831182404905411, 0.0011662364809810822, 0.0005831182404905411, 1.0, -1.9444503833391868, 0.947030926594665,
          0.0013004685118476053, 0.0026009370236952105, 0.0013004685118476053, 1.0, -1.9818336271321313, 0.9879004268013837,
          0.020672237645316043, 0.020672237645316043, 0.0, 1.0, -0.9801695932412566, 0.0]
      design:
        control_weight_R: 1.0641666666666665e-05
        structure_weight: 0.5
        max_spectral_radius: 0.99995
