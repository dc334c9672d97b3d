"""Force control through the ROS graph: real nodes on real rclpy executors, one process, this session's domain.

- panda_press_{hogan,force_cancel} recorded by fc-bringup --record (lockstep): the bag's force metrics, set-point
  and estimate included, equal the offline run's;
- the set-point step of panda_press_step_hogan goes over the real ~/target_wrench topic (the trajectory node
  publishes it) and lands on the step the offline runner applies it at;
- the controller node's topic and services: a target from another node, refusals with their reason.
"""

import json
import math

import numpy as np
import pytest
import yaml
from conftest import CONFIG, DEADLINE_S
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.nodes.controller_node import ImpedanceControllerNode
from fc_impedance.nodes.force_control_io import TARGET_QOS
from fc_impedance.tools import bringup
from fc_impedance.tools.bringup import Graph
from fc_impedance.tools.report import series_from_bag
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

pytestmark = pytest.mark.ros

TOPICS = ['/joint_states', '/wall/wrench', '/effort_controller/commands', '/reference', '/clock',
          '/impedance_controller/status', '/impedance_controller/force_setpoint',
          '/impedance_controller/wrench_estimate']


def shortened(tmp_path, name, duration):
    """The scenario file with a shorter run and a recorder section that keeps the force-control topics."""
    document = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    document['simulator']['ros__parameters']['duration_s'] = duration
    document['recorder'] = {'ros__parameters': {'topics': TOPICS}}
    document['/**']['ros__parameters']['robot_description_file'] = \
        'package://example-robot-data/robots/panda_description/urdf/panda.urdf'
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def same(first, second) -> bool:
    if isinstance(first, list):
        return len(first) == len(second) and all(same(a, b) for a, b in zip(first, second, strict=True))
    if isinstance(first, float) and math.isnan(first):
        return isinstance(second, float) and math.isnan(second)
    return first == pytest.approx(second, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('name', ['panda_press_hogan', 'panda_press_force_cancel'])
def test_the_bags_force_metrics_equal_the_offline_runs(tmp_path, name, capfd):
    path = shortened(tmp_path, name, 3.2)  # contact near 1.57 s, the slide from 2.5 s
    bag = tmp_path / 'bag'
    assert bringup.main([str(path), '--record', str(bag)]) == 0
    scenario = load_scenario(path)
    recorded, offline = compute_metrics(series_from_bag(bag, scenario)), compute_metrics(run_scenario(scenario))
    assert offline['sliding_samples'] > 500 and offline['force_setpoint_n'] == 10.0
    keys = ['force_setpoint_n', 'first_contact_s', 'first_contact_overshoot_n', 'settling_time_s', 'contact_losses',
            'mean_force_error_n', 'rms_force_error_n', 'tangential_rms_error_m', 'sliding_samples',
            'peak_contact_force_n', 'max_abs_torque_nm']
    if name.endswith('force_cancel'):
        keys += ['estimate_rms_error_n', 'free_space_estimate_median_n', 'free_space_estimate_max_n']
    print(json.dumps({key: [recorded.get(key), offline.get(key)] for key in keys}))
    for key in keys:
        assert same(recorded[key], offline[key]), (key, recorded[key], offline[key])


def test_the_set_point_step_arrives_through_the_real_topic_at_its_step(tmp_path):
    path = shortened(tmp_path, 'panda_press_step_hogan', 4.4)  # 5 N, then 15 N from t = 4 s
    with Graph(path, collect=True) as graph:
        seen = []
        listener = Node('test_target_listener', context=graph.context)
        listener.create_subscription(WrenchStamped, '/impedance_controller/target_wrench', seen.append, TARGET_QOS)
        graph.add_node(listener)
        graph.run(timeout_sec=600)
        series, core = graph.time_series(), graph.controller.core
    assert [(m.header.stamp.sec, m.header.stamp.nanosec, m.wrench.force.z) for m in seen] == [(4, 0, 15.0)]
    assert core.force_loop.target.tolist() == [0.0, 0.0, 15.0]
    offline = run_scenario(load_scenario(path))
    np.testing.assert_array_equal(series.q, offline.q)  # the same steps: the step applied where the runner applies it
    np.testing.assert_array_equal(series.torque, offline.torque)
    assert offline.wrench[-1, 2] == pytest.approx(-15.0, rel=0.02)  # pressing 15 N by the end (the table: -z)


def _call(nodes, client, timeout=DEADLINE_S):
    future = client.call_async(Trigger.Request())
    return nodes.wait(future, timeout)


def test_the_controller_takes_a_target_from_another_node_and_refuses_bad_ones(ros_nodes):
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('mode', value='force_cancel'), Parameter('force_control.target', value=[20.0, 0.0, 0.0])]))
    user = ros_nodes.add(Node('test_user', context=ros_nodes.context))
    publisher = user.create_publisher(WrenchStamped, '/impedance_controller/target_wrench', TARGET_QOS)
    start = user.create_client(Trigger, '/impedance_controller/start_force_control')
    stop = user.create_client(Trigger, '/impedance_controller/stop_force_control')
    calibrate = user.create_client(Trigger, '/impedance_controller/calibrate')
    assert ros_nodes.spin_until(lambda: publisher.get_subscription_count() >= 1 and start.service_is_ready()
                                and stop.service_is_ready() and calibrate.service_is_ready())
    message = WrenchStamped()
    message.wrench.force.x = 30.0
    publisher.publish(message)
    assert ros_nodes.spin_until(lambda: controller.core.force_loop.target[0] == 30.0)
    message.header.frame_id = 'world'
    message.wrench.force.x = 40.0
    publisher.publish(message)
    assert ros_nodes.spin_until(lambda: controller.core.rejected_inputs == 1)
    assert controller.core.force_loop.target[0] == 30.0
    response = _call(ros_nodes, stop)
    assert not response.success and response.message == 'force control is off'
    response = _call(ros_nodes, start)
    assert response.success and 'x 30 N along the base frame' in response.message
    response = _call(ros_nodes, start)
    assert not response.success and response.message == 'force control is already on'
    response = _call(ros_nodes, calibrate)
    assert not response.success and 'needs free space' in response.message
    assert _call(ros_nodes, stop).success
    assert controller.status_values()['force_control'] == 'releasing'
