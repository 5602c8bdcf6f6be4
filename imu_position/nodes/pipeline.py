"""The `pipeline` executable: driver -> calibrator -> estimator in one process, without DDS
between them.

    ros2 run imu_position pipeline --ros-args -p source:=file -p log_file:=LOG.BIN
    ros2 launch imu_position pipeline.launch.py single_process:=true source:=file log_file:=LOG

The process holds the same three nodes as the three-process chain (imu_position.nodes.driver,
.calibrator, .estimator, unchanged), with their names, parameters, services and outputs, so
the same parameter files (sections driver:, calibrator:, estimator:) and `ros2 param set
/estimator ...` apply; plus a node `pipeline` with its own parameters
(imu_position/estimator/pipeline.py, config/pipeline.yaml): output_every and
intermediate_topics.

Samples are handed over in process: the driver's imu/data_raw and imu/mag publishers and the
calibrator's imu/calibrated/* publishers are replaced by links that call the next node's
message callback with the message itself (no serialisation, no DDS), and publish on DDS as
well only with intermediate_topics and a subscriber. The calibrator's and the estimator's
own DDS inputs are remapped to hidden topics nobody publishes on (so an intermediate topic
published here is not taken a second time). The estimator publishes pose, odom, imu/data and
TF for the estimates EveryNth keeps (output_every); the driver's replay ticks once per kept
estimate (estimator.pipeline.replay_samples_per_tick). One executor (the estimator's `executor` parameter: auto is
events, or single_threaded when the driver reads a live device, whose reader thread wakes the
executor by a guard condition) spins all four nodes in one thread.
"""
from __future__ import annotations

import sys

from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.node import Node

from imu_position.errors import InputError
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from imu_position.estimator.pipeline import (PIPELINE_PARAMETERS, EveryNth, InProcessLink,
                                             Latency, NotifyingPublisher,
                                             replay_samples_per_tick)
from imu_position.nodes.calibrator import CalibratorNode
from imu_position.nodes.common import (diagnostic_status, make_executor, publish_diagnostics,
                                       run_node)
from imu_position.nodes.driver import DriverNode
from imu_position.nodes.estimator import EstimatorNode
from imu_position.nodes.ros_parameters import declare_parameters
from imu_position.parameters import ParameterError, executor_for

NODE_NAME = 'pipeline'


def _hidden_inputs(node_name: str) -> list:
    """Remap a stage's DDS inputs to topics nobody publishes on (it is fed in process)."""
    return ['--ros-args',
            '-r', f'imu/data_raw:=_{NODE_NAME}/{node_name}/imu_in',
            '-r', f'imu/mag:=_{NODE_NAME}/{node_name}/mag_in']


class PipelineNode(Node):
    """The `pipeline` node: the pipeline's own parameters, and the wiring of the stages."""

    def __init__(self, estimator: EstimatorNode, calibrator: CalibratorNode,
                 driver: DriverNode, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_parameters(self, PIPELINE_PARAMETERS, on_change=self._on_change)
        self.decimator = EveryNth(self._values['output_every'])
        self._driver = driver
        # the driver's replay ticks follow output_every, unless its samples_per_tick is set
        driver.set_automatic_samples_per_tick(
            replay_samples_per_tick(self._values['output_every']))
        dds = self._values['intermediate_topics']

        # calibrator -> estimator (the estimator copies the stamps it keeps: the driver refills
        # one message, and one stamp, per sample)
        calibrator._imu_pub = InProcessLink([estimator._on_imu],
                                            calibrator._imu_pub if dds else None)
        calibrator._mag_pub = InProcessLink([estimator._on_mag],
                                            calibrator._mag_pub if dds else None)
        # driver -> calibrator (the calibrator makes a new message of each)
        driver.imu_pub = InProcessLink([calibrator._on_imu], driver.imu_pub if dds else None)
        driver.mag_pub = InProcessLink([calibrator._on_mag], driver.mag_pub if dds else None)
        # the device's own orientation goes nowhere in the chain: on DDS only when asked
        driver.orientation_pub = InProcessLink([], driver.orientation_pub if dds else None)
        # the estimator's outputs (imu/data, pose, odom, TF): every output_every-th estimate;
        # the time from the driver's hand-over of a sample to its pose leaving the process is
        # kept (diagnostics)
        estimator.output_filter = self.decimator.keep
        self.latency = Latency()
        imu_in = driver.imu_pub
        estimator._pose_out = NotifyingPublisher(
            estimator._pose_out, lambda: self.latency.since(imu_in.last_in))
        self._estimator = estimator
        # wait_for_topic on one of the estimator's outputs: wait until that publisher has
        # matched a subscriber (the graph can show a subscription a moment before)
        outputs = {p.topic_name: p for p in (estimator._imu_out, estimator._pose_out,
                                             estimator._odom_out)}
        graph_test = driver.topic_has_subscriber

        def topic_has_subscriber(topic: str) -> bool:
            publisher = outputs.get(driver.resolve_topic_name(topic))
            if publisher is not None:
                return publisher.get_subscription_count() > 0
            return graph_test(topic)

        driver.topic_has_subscriber = topic_has_subscriber
        self.links = {'imu/data_raw': driver.imu_pub, 'imu/mag': driver.mag_pub,
                      'imu/device_orientation': driver.orientation_pub,
                      'imu/calibrated/data_raw': calibrator._imu_pub,
                      'imu/calibrated/mag': calibrator._mag_pub}
        self._diag_out = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = self.create_timer(self._values['diagnostics_period'],
                                             self._publish_diagnostics)
        self.get_logger().info(
            'driver -> calibrator -> estimator in one process, in-process hand-over'
            + (' (intermediate topics also on DDS)' if dds else '')
            + f"; publishing every {self._values['output_every']}. estimate")

    def drain(self, timeout_s: float = 2.0) -> None:
        """Wait (bounded) until the estimator's outputs are acknowledged: before the process
        ends after a replay (shutdown_when_done), so that the last poses are not lost."""
        from rclpy.duration import Duration
        e = self._estimator
        for publisher in (e._imu_out, e._pose_out, e._odom_out):
            inner = getattr(publisher, 'inner', publisher)
            if inner.get_subscription_count():
                inner.wait_for_all_acked(Duration(seconds=timeout_s))

    def _on_change(self, new: dict, changed: dict) -> None:
        if 'output_every' in changed:
            self.decimator.n = new['output_every']
            self._driver.set_automatic_samples_per_tick(
                replay_samples_per_tick(new['output_every']))
        if 'diagnostics_period' in changed and hasattr(self, '_diag_timer'):
            self.destroy_timer(self._diag_timer)
            self._diag_timer = self.create_timer(new['diagnostics_period'],
                                                 self._publish_diagnostics)
        self._values = new

    def diagnostics_status(self) -> DiagnosticStatus:
        values = [(f'handed_over {topic}', str(link.messages)) for topic, link in self.links.items()]
        values += [('output_every', str(self.decimator.n)),
                   ('estimates_not_published', str(self.decimator.skipped))]
        values += [(k, f'{v:.0f}') for k, v in self.latency.summary_us().items()]
        return diagnostic_status(f'{self.get_name()}: in-process chain', DiagnosticStatus.OK,
                                 'driver -> calibrator -> estimator in process', values)

    def _publish_diagnostics(self) -> None:
        publish_diagnostics(self, self._diag_out, self.diagnostics_status())


def make_nodes(**kwargs) -> list:
    """The four nodes, wired; the estimator first (its kernel load is the long part of the
    start, and its inputs must exist before the driver's first sample)."""
    made = []
    try:
        estimator = EstimatorNode(cli_args=_hidden_inputs('estimator'), **kwargs)
        made.append(estimator)
        calibrator = CalibratorNode(cli_args=_hidden_inputs('calibrator'), **kwargs)
        made.append(calibrator)
        driver = DriverNode(**kwargs)
        made.append(driver)
        pipeline = PipelineNode(estimator, calibrator, driver, **kwargs)
        made.append(pipeline)
        # the estimator's executor spins all four: single_threaded when the driver reads a
        # live device (its reader thread wakes the executor by a guard condition)
        pipeline.executor_kind = executor_for(estimator._values['executor'],
                                              live_device=driver._values['source'] != 'file')
        pipeline.get_logger().info(f'all four nodes spun by the {pipeline.executor_kind} executor')
    except BaseException:
        for node in reversed(made):
            node.destroy_node()
        raise
    # the pipeline node first: run_node logs the stop with it
    return [pipeline, estimator, calibrator, driver]


def main(args=None) -> int:
    def finished(nodes) -> bool:
        pipeline, driver = nodes[0], nodes[3]
        if driver.done.is_set() and (driver._values['shutdown_when_done']
                                     or pipeline._values['shutdown_when_done']):
            pipeline.drain()
            pipeline.get_logger().info('replay finished: stopping (shutdown_when_done)')
            return True
        return False

    from imu_position.calibration.config import CALIBRATOR_PARAMETERS
    from imu_position.driver.config import DRIVER_PARAMETERS
    from imu_position.nodes.estimator import PARAMETER_NAMES
    parameters = dict(PARAMETER_NAMES, **{
        NODE_NAME: [s.name for s in PIPELINE_PARAMETERS],
        'calibrator': [s.name for s in CALIBRATOR_PARAMETERS],
        'driver': [s.name for s in DRIVER_PARAMETERS]})
    return run_node(NODE_NAME, make_nodes, args=args, parameters=parameters,
                    start_errors=(InputError, ParameterError, ParameterException,
                                  NameValidationException),
                    make_executor=lambda nodes: make_executor(nodes[0].executor_kind),
                    finished=finished)


if __name__ == '__main__':
    sys.exit(main())
