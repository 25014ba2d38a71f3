"""One "did you mean" rule for every unknown-key message: configs, parameter files, ROS parameters."""

from pcatmd_control.config.key_hints import did_you_mean


def test_a_one_letter_typo_of_a_dotted_key_gets_the_known_key_suggested():
    known = ["specimen.building.floor_masses_kg", "specimen.sample_time_s"]
    assert did_you_mean("specimen.sample_tme_s", known) == " (did you mean specimen.sample_time_s?)"


def test_an_unrelated_key_gets_no_suggestion_and_the_fallback_text():
    assert did_you_mean("colour", ["specimen.sample_time_s"]) == ""
    assert did_you_mean("colour", ["gains.Ga"], otherwise=" (no such key)") == " (no such key)"


def test_ros_parameter_names_are_suggested_in_quotes():
    assert did_you_mean("command_timeout", ["command_timeout_s"], quote="'") == \
        " (did you mean 'command_timeout_s'?)"


def test_the_suggestion_does_not_depend_on_the_order_of_the_known_keys():
    known = ["design.structure_weight", "design.structure_weigth_x", "design.control_weight_R"]
    typo = "design.structure_weigt"
    assert did_you_mean(typo, known) == did_you_mean(typo, known[::-1])
