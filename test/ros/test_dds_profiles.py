"""The nodes load the project's Fast DDS profiles: a service's server waits for a just-discovered client.

Fast DDS's default (0.1 s) let a node started a moment before a call drop its answer ("failed to send
response (timeout)"); hexapod_driver/fastdds_profiles.xml gives service response writers 3 s. The graph
does not show max_blocking_time, so the tests read the profile's other setting, the 60 s lifespan, off a
running node's service writer: that proves the node loaded the file and that rmw_fastrtps applies the
profile named "service" to service writers.
"""

import xml.etree.ElementTree as ET

from hexapod_driver.node_main import DDS_PROFILE_VARS, DDS_PROFILES, use_dds_profiles

NS = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _service_profile(path) -> ET.Element:
    root = ET.parse(path).getroot()
    (prof,) = [p for p in root.iterfind("d:profiles/d:data_writer", NS) if p.get("profile_name") == "service"]
    return prof


def test_the_profile_gives_service_writers_a_blocking_time_of_seconds():
    qos = _service_profile(DDS_PROFILES).find("d:qos", NS)
    block = qos.find("d:reliability/d:max_blocking_time", NS)
    assert float(block.findtext("d:sec", namespaces=NS)) >= 1.0
    assert float(qos.findtext("d:lifespan/d:duration/d:sec", namespaces=NS)) == 60


def test_use_dds_profiles_keeps_a_file_or_rmw_the_environment_names():
    env: dict[str, str] = {}
    assert use_dds_profiles(env) == str(DDS_PROFILES) and env[DDS_PROFILE_VARS[0]] == str(DDS_PROFILES)
    for var in DDS_PROFILE_VARS:
        env = {var: "/lab/dds.xml"}
        assert use_dds_profiles(env) == "/lab/dds.xml" and env == {var: "/lab/dds.xml"}
    env = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert use_dds_profiles(env) is None and env == {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    env = {"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    assert use_dds_profiles(env) == str(DDS_PROFILES)


def _reply_lifespan_s(ros, node: str) -> float:
    topic = f"rr/{node}/get_parametersReply"
    infos = ros.wait_until(lambda: ros.node.get_publishers_info_by_topic(topic, no_mangle=True), 30, topic)
    return infos[0].qos_profile.lifespan.nanoseconds / 1e9


def test_a_node_started_without_a_profiles_file_loads_the_projects(ros, start_node, monkeypatch):
    for var in DDS_PROFILE_VARS:
        monkeypatch.delenv(var, raising=False)
    start_node("evaluation_node", {"robot": "hexapod"}, extra_args=["-r", "__node:=dds_default"],
               log_name="dds_default")
    assert _reply_lifespan_s(ros, "dds_default") == 60.0


def test_a_profiles_file_of_the_users_is_kept(ros, start_node, monkeypatch, tmp_path):
    text = DDS_PROFILES.read_text().replace("<sec>60</sec>", "<sec>7</sec>")
    assert "<sec>7</sec>" in text
    (tmp_path / "lab.xml").write_text(text)
    for var in DDS_PROFILE_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv(DDS_PROFILE_VARS[0], str(tmp_path / "lab.xml"))
    start_node("evaluation_node", {"robot": "hexapod"}, extra_args=["-r", "__node:=dds_lab"], log_name="dds_lab")
    assert _reply_lifespan_s(ros, "dds_lab") == 7.0
