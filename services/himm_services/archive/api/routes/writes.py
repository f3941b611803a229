"""The writes, behind the bearer token: ``POST /robots/{robot_id}/goal`` publishes a goal
on the bus, ``DELETE /maps/{map_id}`` deletes a map and all its versions."""

import logging
import math
import time

from fastapi import APIRouter, Depends
from fastapi.responses import Response

from himm.wire.messages import Goal, MessageError
from himm_services.archive.api.deps import CacheDep, ContextDep, RepoDep, require_write
from himm_services.archive.api.errors import ApiError, error_responses
from himm_services.archive.api.models import GoalIn, GoalOut, MapId, RobotId

log = logging.getLogger("himm.archive.api")

router = APIRouter(tags=["writes"], dependencies=[Depends(require_write)])


@router.post(
    "/robots/{robot_id}/goal",
    response_model=GoalOut,
    status_code=202,
    responses=error_responses(400, 401, 403, 404, 422, 503),
    summary="publish a goal for a robot on the bus",
)
def post_goal(robot_id: RobotId, goal: GoalIn, context: ContextDep) -> GoalOut:
    known = context.registry.view(robot_id) is not None or any(
        r.robot_id == robot_id for r in context.repo.robots()
    )
    if not known:
        raise ApiError(404, f"no robot {robot_id}")
    _check_reach(context, robot_id, goal)
    if context.goals is None:
        raise ApiError(503, "the bus is not available")
    stamp = time.time_ns()
    try:
        message = Goal(
            robot_id=robot_id,
            stamp_ns=stamp,
            frame_id=goal.frame_id,
            x_m=goal.x_m,
            y_m=goal.y_m,
            tolerance_m=goal.tolerance_m,
        )
    except MessageError as exc:
        raise ApiError(422, f"body: {exc}") from None
    try:
        context.goals(message)
    except Exception as exc:  # noqa: BLE001 - a bus failure is the bus's, not the client's
        log.error("goal publish failed: %s", exc)
        raise ApiError(503, f"the bus is not available ({exc})") from None
    context.counters.add("goals_published")
    return GoalOut(robot_id=robot_id, published=True, stamp_ns=stamp, goal=goal)


def _check_reach(context: ContextDep, robot_id: str, goal: GoalIn) -> None:
    """A 422 for a goal farther than ``HIMM_MAX_GOAL_DISTANCE_M`` from the robot's live
    map (the robot is on its map; the planner refuses such a goal too)."""
    found = context.registry.live_bounds(robot_id)  # the box only: no copy of the grid
    if found is None:
        return
    box, s = found
    dx = max(box.ix0 * s - goal.x_m, 0.0, goal.x_m - box.ix1 * s)
    dy = max(box.iy0 * s - goal.y_m, 0.0, goal.y_m - box.iy1 * s)
    away = math.hypot(dx, dy)
    limit = context.settings.max_goal_distance_m
    if away > limit:
        raise ApiError(
            422,
            f"body.x_m, body.y_m: the goal is {away:.0f} m from robot {robot_id}'s map; "
            f"the limit is {limit:g} m",
        )


@router.delete(
    "/maps/{map_id}",
    status_code=204,
    response_class=Response,
    responses=error_responses(401, 403, 404, 422),
    summary="delete a map and all its versions",
)
def delete_map(map_id: MapId, repo: RepoDep, cache: CacheDep) -> Response:
    if not repo.delete_map(map_id):
        raise ApiError(404, f"no map {map_id}")
    cache.forget(map_id)
    log.info("map %s deleted over HTTP", map_id)
    return Response(status_code=204)
