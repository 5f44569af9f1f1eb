"""Every node process gets the rig's Fast DDS profile unless the user chose one."""

from maryland_sim.ros.dds import PROFILE_VARIABLE, RIG_PROFILE, use_rig_profile


def test_an_unset_variable_points_at_the_shipped_profile():
    env = {}
    assert use_rig_profile(env) == str(RIG_PROFILE) == env[PROFILE_VARIABLE]
    assert RIG_PROFILE.name == "fastdds_profile.xml"
    assert "heartbeat_period" in RIG_PROFILE.read_text()


def test_the_users_profile_wins():
    env = {PROFILE_VARIABLE: "/etc/my_profile.xml"}
    assert use_rig_profile(env) == "/etc/my_profile.xml" == env[PROFILE_VARIABLE]


def test_an_empty_variable_means_fast_dds_defaults():
    env = {PROFILE_VARIABLE: ""}
    assert use_rig_profile(env) is None and PROFILE_VARIABLE not in env
