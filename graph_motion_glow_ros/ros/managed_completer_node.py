"""The ``completer_managed`` node: the completer as a managed (lifecycle) node.

The same node as ``completer`` (``ros.completer_node.CompleterNode``: parameters, model, mapping,
session, topics), its construction steps spread over the lifecycle transitions:

- construction declares the parameters (state *unconfigured*);
- ``configure`` loads and checks the model and the marker mapping and creates the session and the
  publishers; a bad model file, mapping or parameter fails the transition with one error line
  naming it, and the node stays *unconfigured*;
- ``activate`` creates the subscriptions and starts the worker and the timers;
- ``deactivate`` stops the timers and the worker and removes the subscriptions: nothing is
  published, the loaded model stays (activating again starts at once);
- ``cleanup`` (and ``shutdown``) frees the model, the session and the publishers.

A lifecycle manager drives it through ``~/change_state`` and ``~/get_state`` (``lifecycle_msgs``),
or ``completer.launch.py managed:=true`` does (docs/ros.md).
"""

from __future__ import annotations

import gc
import sys
from typing import Any

import rclpy
from lifecycle_msgs.srv import ChangeState
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from graph_motion_glow_ros.core.completer_parameters import NODE_NAME
from graph_motion_glow_ros.core.completion import ModelLoadError
from graph_motion_glow_ros.ros.completer_node import CompleterNode, StartupError, build_parser
from graph_motion_glow_ros.ros.spinning import serve

EXECUTABLE = "completer_managed"


class ManagedCompleterNode(LifecycleNode, CompleterNode):
    """The completer whose model, topics and timers follow the lifecycle states."""

    def __init__(self, **node_kwargs: Any) -> None:
        LifecycleNode.__init__(self, NODE_NAME, **node_kwargs)
        self.completer = self.session = None
        self.declare_node_parameters()
        self._refuse_unavailable_transitions()

    def _refuse_unavailable_transitions(self) -> None:
        """Answer ``success: false`` to a transition the current state does not have: rclpy's own
        ``change_state`` handler raises out of the executor on one, which would end the node."""
        service = self._service_change_state
        handle = service.callback

        def change_state(
            request: ChangeState.Request, response: ChangeState.Response
        ) -> ChangeState.Response:
            available = {t[0]: t[1] for t in self._state_machine.available_transitions}
            if (
                request.transition.id not in available
                and request.transition.label not in available.values()
            ):
                self.get_logger().warning(
                    f"refused transition {request.transition.id} "
                    f"{request.transition.label!r} from "
                    f"state {self._state_machine.current_state[1]!r} "
                    f"(available: {sorted(available.values())})"
                )
                response.success = False
                return response
            return handle(request, response)

        service.callback = change_state

    def _read_tunables(self) -> None:
        if self.session is not None:  # parameters set while unconfigured are read at configure
            super()._read_tunables()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.completer = self.load_completer()
            self.skeleton = self.completer.skeleton
            self.mapping = self.load_mapping()
        except (ModelLoadError, StartupError) as exc:
            self.get_logger().error(f"configure failed: {exc}")
            self.completer = None
            return TransitionCallbackReturn.FAILURE
        self.create_session()
        self.create_publishers()
        self.get_logger().info(
            f"configured: model {self.session.model_id}, mapping {self.mapping.name!r}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.create_subscriptions()
        self.start()
        self.get_logger().info(
            f"completing {self.skeleton.num_joints} joints at {1.0 / self.session.period_s:g} Hz"
        )
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop()
        self.get_logger().info("deactivated: model kept, nothing published")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._free()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop()
        self._free()
        return TransitionCallbackReturn.SUCCESS

    def _stop(self) -> None:
        """Timers, worker and subscriptions of the active state (if any)."""
        if getattr(self, "_tick_timer", None) is not None:
            self.close()
            self._tick_timer = None
        for subscription in getattr(self, "_input_subscriptions", []):
            self.destroy_subscription(subscription)
        self._input_subscriptions = []

    def _free(self) -> None:
        """Publishers, session and model of the configured state."""
        for name in (
            "_pose_pub",
            "_cloud_pub",
            "_samples_pub",
            "_mean_pub",
            "_vis_pub",
            "_diag_pub",
        ):
            publisher = getattr(self, name, None)
            if publisher is not None:
                self.destroy_publisher(publisher)
                setattr(self, name, None)
        self.completer = self.session = None
        gc.collect()
        self.get_logger().info("cleaned up: model freed")


def main(argv: list[str] | None = None) -> int:
    """Run the managed node until Ctrl-C (it starts unconfigured)."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    parser.prog = EXECUTABLE
    parser.parse_args(rclpy.utilities.remove_ros_args(argv))
    rclpy.init(args=argv)
    return serve(EXECUTABLE, ManagedCompleterNode, (StartupError,), ManagedCompleterNode._stop)
