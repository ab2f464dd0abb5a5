"""Plain-loop ports of agent2d's opponent checks (HFO's src/chain_action), the independent
references the surrogate's vectorised checks are tested against: rcsc's integer dash table,
FieldAnalyzer::predict_player_turn_cycle, StrictCheckPassGenerator and
ShortDribbleGenerator::checkOpponent, for players seen this cycle (pos count 0)."""

import math

import numpy as np

BALL_DECAY, PLAYER_DECAY = 0.94, 0.4
BALL_SPEED = 3.0
REAL_SPEED_MAX = 1.0  # 100 x 0.006 / (1 - 0.4)
CATCHABLE_AREA = math.hypot(1.0 / 2.0, 1.2)  # rcsc ServerParam::catchableArea()
KICKABLE_AREA = 1.085
PENALTY_AREA_X, PENALTY_AREA_HALF_WIDTH = 36.0, 20.16
# rcsc PlayerType's dash distance table: metres covered after n full dashes from rest.
DASH_TABLE = np.cumsum([REAL_SPEED_MAX * (1.0 - PLAYER_DECAY**n) for n in range(1, 51)])


def cycles_to_reach(distance):
    """PlayerType::cyclesToReachDistance."""
    if distance <= 0.001:
        return 0
    return int(np.searchsorted(DASH_TABLE, distance - 0.001)) + 1


def turns(body, speed, angle, distance, dist_thr, back_dash=True, min_margin=15.0):
    """FieldAnalyzer::predict_player_turn_cycle (degrees inside)."""
    diff = abs((math.degrees(angle - body) + 180.0) % 360.0 - 180.0)
    if back_dash and distance < 5.0 and diff > 90.0:
        diff = abs(diff - 180.0)
    margin = 180.0
    if dist_thr < distance:
        margin = max(min_margin, math.degrees(math.asin(dist_thr / distance)))
    count = 0
    while diff > margin:
        diff -= 180.0 / (1.0 + 5.0 * speed)
        speed *= PLAYER_DECAY
        count += 1
    return count


def heading(vector):
    return math.atan2(vector[1], vector[0])


def in_penalty_area(point):
    return point[0] >= PENALTY_AREA_X and abs(point[1]) <= PENALTY_AREA_HALF_WIDTH


def inertia_point(pos, vel, cycles):
    return pos + vel * (1.0 - PLAYER_DECAY**cycles) / (1.0 - PLAYER_DECAY)


def opponent_reach_step(ball, velocity, point, max_cycle, pos, vel, body, goalie, buffer=None):
    """StrictCheckPassGenerator::predictOpponentReachStep: its margin beyond the control area
    0.5 m short of x 25, else 0.2 m (`buffer` overrides)."""
    if buffer is None:
        buffer = 0.5 if point[0] < 25.0 else 0.2
    for cycle in range(1, max_cycle + 1):
        ball_at = ball + velocity * (1.0 - BALL_DECAY**cycle) / (1.0 - BALL_DECAY)
        control = CATCHABLE_AREA if goalie and in_penalty_area(ball_at) else KICKABLE_AREA
        inertia = inertia_point(pos, vel, cycle)
        target_dist = float(np.linalg.norm(inertia - ball_at))
        if target_dist - control - 0.15 < 0.001:
            return cycle
        dash_dist = target_dist - control - buffer
        if dash_dist > REAL_SPEED_MAX * cycle:
            continue
        n_dash = cycles_to_reach(dash_dist)
        if n_dash > cycle:
            continue
        speed = float(np.linalg.norm(vel))
        n_turn = turns(body, speed, heading(ball_at - inertia), target_dist, control)
        if n_turn + n_dash + (1 if n_turn else 0) <= cycle:
            return cycle
    return 1000


def leading_receiver_step(point, ball, pos, vel, body):
    """predictReceiverReachStep ('L') plus createLeadingPass's off-line penalty."""
    inertia = pos + vel / (1.0 - PLAYER_DECAY)
    target_dist = float(np.linalg.norm(point - inertia))
    n_turn = turns(
        body,
        float(np.linalg.norm(vel)),
        heading(point - inertia),
        target_dist,
        KICKABLE_AREA,
        back_dash=False,
    )
    dash_angle = math.degrees(heading(point - pos))
    off_body = abs((dash_angle - math.degrees(body) + 180.0) % 360.0 - 180.0)
    if abs(dash_angle) > 90.0 or off_body > 30.0:
        n_turn += 1
    n_dash = cycles_to_reach(target_dist * 1.05)
    line = (point - ball) / np.linalg.norm(point - ball)
    off_line = abs(line[0] * (pos - ball)[1] - line[1] * (pos - ball)[0])
    return n_turn + n_dash + (1 if n_turn else 0) + math.floor(off_line * 0.3)


def through_receiver_step(point, pos, vel, body):
    """predictReceiverReachStep ('T') plus createThroughPass's step for a receiver not yet
    running that way (faster than 0.2 m/cycle within 15 degrees)."""
    inertia = pos + vel / (1.0 - PLAYER_DECAY)
    target_dist = float(np.linalg.norm(point - inertia))
    speed = float(np.linalg.norm(vel))
    n_turn = turns(body, speed, heading(point - inertia), target_dist, KICKABLE_AREA, False)
    n_dash = cycles_to_reach(target_dist)
    move = math.degrees(heading(point - inertia) - heading(vel))
    running = speed > 0.2 and abs((move + 180.0) % 360.0 - 180.0) < 15.0
    return n_turn + n_dash + (1 if n_turn else 0) + (0 if running else 1)


def offside_line(ball, ball_vel, opponent_pos):
    """WorldModel's offside line: the second-deepest opponent's x (not below 0), or the
    ball's next x when that is farther."""
    second = sorted(float(p[0]) for p in opponent_pos)[-2]
    return max(max(second, 0.0), float(ball[0] + ball_vel[0]))


def pass_is_safe(ball, point, kind, receiver, opponents, one_kick_speed, ball_vel=(0.0, 0.0)):
    """createDirectPass / createLeadingPass / createThroughPass (`kind` "direct", "leading"
    or "through") and createPassCommon for one receive point: no receiver beyond the offside
    line (updateReceiver), the fastest receivable ball speed, then no opponent (goalie
    first) reaches it in time."""
    pos, vel, body = receiver
    offside = offside_line(ball, np.asarray(ball_vel), opponents[0])
    if pos[0] > offside:
        return False
    distance = float(np.linalg.norm(point - ball))
    min_first = REAL_SPEED_MAX
    if kind == "direct":
        if not 2.2 * KICKABLE_AREA <= distance <= 40.0:
            return False
        min_step, extra, receiver_step = 3, 2, 0
        min_receive = REAL_SPEED_MAX
        max_receive = min(BALL_SPEED * BALL_DECAY**3, KICKABLE_AREA + 0.6 * 1.8)
    elif kind == "leading":
        if not 3.0 <= distance <= 40.0 or point[0] > 49.5 or abs(point[1]) > 31.0:
            return False
        min_step, extra = 4, 3
        receiver_step = leading_receiver_step(point, ball, pos, vel, body)
        min_receive = 0.001
        max_receive = min(BALL_SPEED * BALL_DECAY**4, KICKABLE_AREA + 0.6 * 1.5)
    else:
        min_x = min(min(max(10.0, ball[0] + 10.0), offside - 10.0), PENALTY_AREA_X - 5.0)
        if pos[0] < 1.0 or pos[0] < min_x - 30.0 or point[0] < min_x:
            return False
        if point[0] > 51.0 or abs(point[1]) > 32.5 or not 5.0 <= distance <= 45.0:
            return False
        min_step, extra, min_first = 6, 3, 1.4
        receiver_step = through_receiver_step(point, pos, vel, body)
        min_receive = 0.001
        max_receive = min(BALL_SPEED * BALL_DECAY**6, KICKABLE_AREA + 0.6 * 1.5)
    min_ball_step = math.ceil(
        math.log(1.0 - min(distance * (1.0 - BALL_DECAY) / BALL_SPEED, 0.999))
        / math.log(BALL_DECAY)
    )
    start = max(min_step, min_ball_step, receiver_step)
    for step in range(start, start + extra + 1):
        first = distance * (1.0 - BALL_DECAY) / (1.0 - BALL_DECAY**step)
        if first < min_first:
            return False
        if first > BALL_SPEED:
            continue
        received = first * BALL_DECAY**step
        if received < min_receive:
            return False
        if received > max_receive:
            continue
        kicks = 1 if one_kick_speed >= first else 3 if first > 2.5 else 2 if first > 1.5 else 1
        velocity = (point - ball) / distance * first
        buffer = None
        if kind == "through" and velocity[0] > 2.0 and (point[0] > offside or point[0] > 30.0):
            buffer = 0.0
        reach = min(
            opponent_reach_step(ball, velocity, point, step + kicks + 4, p, v, b, i == 0, buffer)
            for i, (p, v, b) in enumerate(zip(*opponents, strict=True))
        )
        return reach > (step if kind == "through" else step + kicks - 1)
    return False


def dribble_is_safe(ball, trap, dribbler, opponents):
    """ShortDribbleGenerator::checkOpponent for a trap point the dribbler reaches after one
    kick (which its momentum carries it through), its turns (to within 10 degrees) and the
    dashes that leave the ball 0.525 m in front of it (createSelfCache)."""
    pos, vel, body = dribbler
    speed = float(np.linalg.norm(vel)) * PLAYER_DECAY
    after_kick = pos + vel
    diff = abs((math.degrees(heading(trap - after_kick) - body) + 180.0) % 360.0 - 180.0)
    n_turn = 0
    while diff > 10.0:
        diff = max(diff - 180.0 / (1.0 + 5.0 * speed), 0.0)
        speed *= PLAYER_DECAY
        n_turn += 1
    run = max(float(np.linalg.norm(trap - after_kick)) - 0.525, 0.0)
    return trap_is_safe(ball, trap, pos, 1 + n_turn + cycles_to_reach(run), opponents)


def trap_is_safe(ball, trap, pos, dribble_step, opponents):
    """ShortDribbleGenerator::checkOpponent: no opponent (pos, vel, body; the goalie first)
    reaches the trap point before the dribbler at `pos` gets there in `dribble_step`."""
    direction = (trap - ball) / np.linalg.norm(trap - ball)
    for i, (p, v, b) in enumerate(zip(*opponents, strict=True)):
        if np.linalg.norm(p - pos) > 20.0 or (p - ball) @ direction < -4.0:
            continue
        control = CATCHABLE_AREA if i == 0 and in_penalty_area(trap) else KICKABLE_AREA
        opp_pos = inertia_point(p, v, dribble_step)
        target_dist = float(np.linalg.norm(opp_pos - trap))
        if target_dist - control < 0.001:
            return False
        n_dash = cycles_to_reach(target_dist - control * 0.5 - 0.2)
        n_turn = turns(b, float(np.linalg.norm(v)), heading(trap - opp_pos), target_dist, control)
        bonus = (1 if trap[0] < 30.0 else 0) + (1 if trap[0] < 0.0 else 0)
        if n_turn + n_dash + (1 if n_turn else 0) - bonus <= dribble_step:
            return False
    return True


def _degrees_to(vector):
    return math.degrees(math.atan2(vector[1], vector[0]))


def _angle_diff(a, b):
    """|AngleDeg(a) - AngleDeg(b)| in degrees, [0, 180]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _polar(radius, degrees):
    return np.array(
        [radius * math.cos(math.radians(degrees)), radius * math.sin(math.radians(degrees))]
    )


def is_dodge_situation(pos, target, opponents, dash_count=2):
    """Body_Dribble2008::isDodgeSituation, opponents seen this cycle."""
    target_angle = _degrees_to(np.subtract(target, pos))
    consider = min(1.05 * dash_count * 1.5, 10.0)
    for opp in sorted(opponents, key=lambda o: math.dist(o, pos)):
        rel = np.subtract(opp, pos)
        dist = math.hypot(*rel)
        diff = _angle_diff(_degrees_to(rel), target_angle)
        # Sector2D(pos, 0.6, min(4, dash_count) * realSpeedMax, target -+ 20)
        if 0.6 <= dist <= min(4, dash_count) * REAL_SPEED_MAX and diff <= 20.0:
            return True
        buf = 30.0 / dist if 3.0 < dist < consider else 0.0
        if dist < 1.0 or (dist < 1.5 and diff < 120.0) or (dist < consider and diff < 60.0 + buf):
            return True
    return False


def avoid_angle(pos, body, target_angle, opponents):
    """Body_Dribble2008::getAvoidAngle, opponents seen this cycle: (degrees, which rule gave
    it: "body", "search" or "congestion")."""
    opps = sorted(opponents, key=lambda o: math.dist(o, pos))
    dists = [math.dist(o, pos) for o in opps]
    angles = [_degrees_to(np.subtract(o, pos)) for o in opps]
    if dists[0] < 3.0:
        angle = body
        for _ in range(2):
            sub = np.asarray(pos) + _polar(4.4, angle)
            if abs(sub[0]) <= 52.5 - 1.8 and abs(sub[1]) <= 34.0 - 1.8:
                success = True
                for opp, dist, opp_angle in zip(opps, dists, angles, strict=True):
                    if dist > 20.0:
                        break
                    if (dist < 5.0 and _angle_diff(opp_angle, angle) < 30.0) or math.dist(
                        sub, opp
                    ) ** 2 < 9.0:
                        success = False
                        break
                if success:
                    return angle, "body"
            angle -= 180.0
    sign = -1.0 if pos[1] < 0.0 else 1.0
    for i in range(1, 10):
        angle = target_angle + sign * 36.0 * ((i + 1) // 2)
        sign *= -1.0
        sub = np.asarray(pos) + _polar(4.4, angle)
        if abs(sub[0]) > 52.5 - KICKABLE_AREA - 0.2 or abs(sub[1]) > 34.0 - KICKABLE_AREA - 0.2:
            continue
        if sub[0] < 30.0 and sub[0] < pos[0] - 2.0:
            continue
        success = True
        for opp, dist, opp_angle in zip(opps, dists, angles, strict=True):
            if dist > 20.0:
                break
            add = min(180.0 - 60.0, 5.8 / dist)
            if (dist < 5.0 and _angle_diff(opp_angle, angle) < 60.0 + add) or math.dist(
                sub, opp
            ) ** 2 < 4.4**2:
                success = False
                break
        if success:
            return angle, "search"
    best_score, best = 10000.0, np.asarray(pos, float)
    x_i = min(max(30.0 - pos[0], -8.0), 0.0)
    while x_i < 8.5:
        y_i = -8.0
        while y_i < 8.5:
            cand = np.asarray(pos) + [x_i, y_i]
            if abs(cand[0]) <= 52.5 - 2.0 and abs(cand[1]) <= 34.0 - 2.0:
                score = sum(
                    1.0 / math.dist(o, cand) ** 2 for o in opps if math.dist(o, cand) ** 2 <= 225.0
                )
                if score < best_score:
                    best_score, best = score, cand
            y_i += 1.0
        x_i += 1.0
    return _degrees_to(best - np.asarray(pos)), "congestion"


def dodge_target(pos, body, target, opponents):
    """Body_Dribble2008::doDodge's new target (or `target` when it does not dodge) and
    whether it kicks the ball away at once (doAvoidKick)."""
    if not is_dodge_situation(pos, target, opponents):
        return np.asarray(target, float), False
    angle, _ = avoid_angle(pos, body, _degrees_to(np.subtract(target, pos)), opponents)
    rel = _polar(6.0, angle)
    new = np.asarray(pos) + rel
    if abs(new[0]) > 52.5 - 1.0:
        new = np.asarray(pos) + _polar(6.0 * (1.0 - (abs(new[0]) - 51.5) / abs(rel[0])), angle)
    if abs(new[1]) > 34.0 - 1.0:
        new = np.asarray(pos) + _polar(6.0 * (1.0 - (abs(new[1]) - 33.0) / abs(rel[1])), angle)
    emergency = False
    for opp in sorted(opponents, key=lambda o: math.dist(o, pos)):
        dist = math.dist(opp, pos)
        if dist > 3.0:
            break
        if _angle_diff(_degrees_to(np.subtract(opp, pos)), angle) > 90.0:
            continue
        if dist < KICKABLE_AREA + 0.3:
            emergency = True
            break
    return new, emergency


def _existing_kickable_opponent(ball, pos, opponents, goalies, min_opp_dist):
    """Body_Dribble2008::existKickableOpponent: (an opponent reaches `ball`, the updated
    min_opp_dist)."""
    order = sorted(range(len(opponents)), key=lambda i: math.dist(opponents[i], pos))
    for i in order:
        if math.dist(opponents[i], pos) > 30.0:
            break
        d = math.dist(opponents[i], ball)
        if goalies[i] and in_penalty_area(ball):
            if d < CATCHABLE_AREA:
                return True, min_opp_dist
            min_opp_dist = min(min_opp_dist, d - CATCHABLE_AREA)
        if d < KICKABLE_AREA + 0.2:
            return True, min_opp_dist
        min_opp_dist = min(min_opp_dist, d)
    return False, min_opp_dist


def _kick_rate(pos, body, ball):
    rel = np.subtract(ball, pos)
    dir_diff = _angle_diff(_degrees_to(rel), body)
    dist = max(0.0, math.hypot(*rel) - 0.3 - 0.085)
    return 0.027 * (1.0 - 0.25 * dir_diff / 180.0 - 0.25 * min(dist / 0.7, 1.0))


def keep_dribble_solutions(pos, vel, body, ball, ball_vel, opponents, goalies):
    """Body_Dribble2008::doKickDashesWithBall's search with simulateKickDashes (full stamina, a
    forward dash of 100, DRIBBLE_TO's 2 dashes, `body` in degrees): every kick that keeps the
    ball, in search order, as (dashes, min_opp_dist, ball_forward_travel, first ball velocity)."""
    pos, vel, ball, ball_vel = (np.asarray(a, float) for a in (pos, vel, ball, ball_vel))
    cache, v = [pos + vel], vel * PLAYER_DECAY
    for _ in range(12):
        v = v + _polar(0.6, body)
        speed = math.hypot(*v)
        if speed > 1.05:
            v = v * 1.05 / speed
        cache.append(cache[-1] + v)
        v = v * PLAYER_DECAY

    def on_pitch(p):
        return abs(p[0]) <= 52.5 - 0.2 and abs(p[1]) <= 34.0 - 0.2

    def rel(p, me):
        d = np.subtract(p, me)
        c, s = math.cos(math.radians(body)), math.sin(math.radians(body))
        return d[0] * c + d[1] * s, -d[0] * s + d[1] * c

    kick_rate = _kick_rate(pos, body, ball)
    solutions = []
    first_dist = 0.3 + 0.085 + 0.15
    dist_step = (KICKABLE_AREA + 0.2 - first_dist) / 9
    for _ in range(10):
        angle_step = 0.1 * 360.0 / (2.0 * first_dist * math.pi)
        arc = 240.0 if first_dist < KICKABLE_AREA - 0.1 else 160.0
        divs = math.ceil(arc / angle_step) + 1
        angle = body - angle_step * (divs // 2)
        for _ in range(divs):
            first = cache[0] + _polar(first_dist, angle)
            first_vel = first - ball
            accel = math.hypot(*(first_vel - ball_vel))
            angle += angle_step
            if not on_pitch(first) or math.hypot(*first_vel) > BALL_SPEED:
                continue
            if accel > 2.7 or accel > kick_rate * 100.0:
                continue
            reached, min_dist = _existing_kickable_opponent(first, pos, opponents, goalies, 1000.0)
            if reached:
                continue
            b, bv, count, moved = first.copy(), first_vel * BALL_DECAY, 0, np.zeros(2)
            for me in cache[1:]:
                b = b + bv
                if not on_pitch(b):
                    break
                x, y = rel(b, me)
                d = math.hypot(x, y)
                ball_travel, my_travel = math.dist(b, ball), math.dist(me, pos)
                if d < 0.385 - min(0.02 * ball_travel + 0.03 * my_travel, 0.1) + 0.2:
                    break
                if count == 1 and x > 0.0 and d > KICKABLE_AREA - 0.25:
                    break
                if d > KICKABLE_AREA - 0.2:
                    break
                if x > KICKABLE_AREA - min(0.02 * ball_travel + 0.04 * my_travel, 0.2) - 0.2:
                    break
                if (
                    abs(y)
                    > KICKABLE_AREA - min(0.02 * ball_travel + 0.055 + my_travel, 0.35) - 0.15
                ):
                    break
                reached, min_dist = _existing_kickable_opponent(
                    b, pos, opponents, goalies, min_dist
                )
                if reached:
                    break
                moved, count = b - ball, count + 1
                bv = bv * BALL_DECAY
            if count > 0:
                solutions.append((count, min_dist, rel(ball + moved, ball)[0], first_vel))
        first_dist += dist_step

    return solutions


def keep_dribble_better(a, b):
    """KeepDribbleCmp: solution `a` goes before `b`."""
    if a[0] != b[0]:
        return a[0] > b[0]
    if a[1] > 5.0 and b[1] > 5.0:
        return a[2] > b[2]
    return a[1] > b[1]


def keep_dribble_kick(solutions):
    """doKickDashesWithBall's choice (std::min_element with KeepDribbleCmp) of
    `keep_dribble_solutions`, or None when there is none."""
    if not solutions:
        return None
    best = solutions[0]
    for solution in solutions[1:]:
        if keep_dribble_better(solution, best):
            best = solution
    return best


def short_dribble_courses(pos, vel, body, ball, ball_vel):
    """ShortDribbleGenerator::createCourses and simulateKickTurnsDashes (full stamina, `body`
    in degrees): every course it keeps before checkOpponent, as (trap, first ball velocity,
    dribble step), in its order."""
    pos, vel, ball, ball_vel = (np.asarray(a, float) for a in (pos, vel, ball, ball_vel))
    courses = []
    for a in range(16):
        dash_angle = body + 22.5 * a
        if pos[0] < 16.0 and _angle_diff(dash_angle, 0.0) > 100.0:
            continue
        n_turn, speed = 0, math.hypot(*vel) * PLAYER_DECAY
        dir_diff = _angle_diff(22.5 * a, 0.0)
        while dir_diff > 10.0:
            dir_diff = max(dir_diff - 180.0 / (1.0 + 5.0 * speed), 0.0)
            speed *= PLAYER_DECAY
            n_turn += 1
        if n_turn >= 3:
            continue
        dash_angle += -dir_diff if 22.5 * a < 180.0 else dir_diff
        cache, v = [pos + vel], vel * PLAYER_DECAY
        for _ in range(n_turn):
            cache.append(cache[-1] + v)
            v = v * PLAYER_DECAY
        for _ in range(4):
            v = v + _polar(0.6, dash_angle)
            cache.append(cache[-1] + v)
            v = v * PLAYER_DECAY
        kick_rate = _kick_rate(pos, body, ball)
        for n_dash in (4, 3, 2):
            trap = cache[n_turn + n_dash] + _polar(0.525, dash_angle)
            if abs(trap[0]) > 51.5 or abs(trap[1]) > 33.0:
                continue
            step = 1 + n_turn + n_dash
            first_vel = (trap - ball) / ((1.0 - BALL_DECAY**step) / (1.0 - BALL_DECAY))
            accel = math.hypot(*(first_vel - ball_vel))
            if accel / kick_rate > 100.0 or accel > 2.7 or math.hypot(*first_vel) > BALL_SPEED:
                continue
            if math.dist(ball + first_vel, cache[0]) < 0.3 + 0.085 + 0.1:
                continue
            courses.append((trap, first_vel, step))
    return courses


def can_shoot_from(pos, opponents, goalies):
    """FieldAnalyzer::can_shoot_from for the holder itself (SHOOT_ANGLE_THRESHOLD 20),
    opponents as (pos, vel) pairs."""
    if math.dist(pos, (52.5, 0.0)) > 17.0:
        return False
    minus_angle = _degrees_to(np.subtract((52.5, -6.51), pos))
    plus_angle = _degrees_to(np.subtract((52.5, 6.51), pos))
    seen = []
    for (p, v), goalie in zip(opponents, goalies, strict=True):
        if math.dist(p, pos) > 20.0:
            continue
        stop = np.asarray(p) + np.asarray(v) / (1.0 - PLAYER_DECAY)
        control = 1.2 if goalie else KICKABLE_AREA
        hide = math.degrees(math.asin(min(control / math.dist(stop, pos), 1.0)))
        seen.append((_degrees_to(stop - np.asarray(pos)), hide))
    width = _angle_diff(plus_angle, minus_angle)
    step = max(2.0, width / 10.0)
    best, a = 0.0, 0.0
    while a < width + 0.001:
        clearest = 180.0
        for angle, hide in seen:
            clearest = min(clearest, _angle_diff(angle, minus_angle + a) - hide)
            if clearest < 20.0:
                break
        best = max(best, clearest)
        a += step
    return best >= 20.0


def goalie_target_point(
    ball, ball_vel, teammate_reach, opponent_reach, opponent_kicks, base_move_x=-49.8, x_back=7.0
):
    """Bhv_GoalieBasicMove::getTargetPoint, in agent2d's own frame (its goal at x -52.5): the
    ball and the point are mirrored in x on the way in and out."""
    half_length, goal_half_width = 52.5, 7.01
    danger_move_x = -51.5
    ball = np.array([-ball[0], ball[1]])
    ball_vel = np.array([-ball_vel[0], ball_vel[1]])

    def inertia(start, cycles):
        return start + ball_vel * (1.0 - BALL_DECAY**cycles) / (1.0 - BALL_DECAY)

    reach_step = 0 if opponent_kicks else min(teammate_reach, opponent_reach)
    base_pos = inertia(ball, reach_step)
    target = None
    if base_pos[1] > goal_half_width + 3.0:
        angle = math.degrees(heading(np.array([-half_length, goal_half_width]) - base_pos))
        if -140.0 < angle < -90.0:
            target = (danger_move_x, goal_half_width + 0.001)
    elif base_pos[1] < -goal_half_width - 3.0:
        angle = math.degrees(heading(np.array([-half_length, -goal_half_width]) - base_pos))
        if 90.0 < angle < 140.0:
            target = (danger_move_x, -goal_half_width - 0.001)
    near_line = base_pos[0] < -half_length + 8.0 and abs(base_pos[1]) > goal_half_width + 2.0
    if target is None and near_line:
        target = (base_move_x, math.copysign(goal_half_width - 0.1, base_pos[1]))
    if target is None:
        base_point = np.array([-half_length - x_back, 0.0])
        ball_point = base_pos if opponent_kicks else inertia(base_pos, min(5, opponent_reach))
        ball_point = np.array([max(ball_point[0], base_point[0] + 0.1), ball_point[1]])
        share = (base_move_x - base_point[0]) / (ball_point[0] - base_point[0])
        move_y = base_point[1] + share * (ball_point[1] - base_point[1])
        target = (base_move_x, min(max(move_y, -goal_half_width + 0.5), goal_half_width - 0.5))
    return np.array([-target[0], target[1]])
