"""The compiled middle of an inline tick: from the controller to the velocities pymunk is given.

An inline tick (swarmevo/simulation.py) is: the robots credit their last action and change
phase (RobotBatch.begin: Python, since selection and mutation draw from each robot's
generator), then this part, then pymunk's step and what follows it (World.advance). This part
runs, in the order of the distributed mode's tick: the controller (robot/controller.act), the
phase bookkeeping (robot/medea.advance), the broker's in-range pairs (comms/broker.in_range_pairs)
and their genomes taken into the listeners' pools (robot/medea.hear), and the commands as the
bodies' velocities (world/sensors.command_velocities); on a tick when no robot changes phase,
also the behaviour sums of the last action (robot/behaviour.observe: begin's, which then skips
them; they read nothing the phase changes write); with a lossy broker, the deliveries lost
(comms/broker.drops, on the uniforms the broker reads ahead) between the pairs and the intake.
`act_route_command` calls those kernels, the compiled functions the cores call one at a time,
so one Python-to-numba crossing replaces seven and the broker's rows are never copied out to
Python.

When the broker is not `direct` (latency or jitter: a queue of deliveries) the broker routes in
Python as in the distributed mode, and only act and advance are compiled here.
"""

import numpy as np

from swarmevo.comms import broker as broker_core
from swarmevo.comms.broker import Broker, Deliveries, drops, in_range_pairs
from swarmevo.robot import behaviour, controller, medea
from swarmevo.robot.jit import compiled
from swarmevo.robot.medea import RobotBatch
from swarmevo.shared import jit
from swarmevo.shared.generation import GenerationRecord
from swarmevo.shared.jit import kernel
from swarmevo.shared.tasks import OBSTACLE
from swarmevo.world import sensors
from swarmevo.world.core import World
from swarmevo.world.sensors import command_velocities

observe = compiled(behaviour.observe)
act = compiled(controller.act)
advance = compiled(medea.advance)
hear = compiled(medea.hear)
phase_masks = compiled(medea.phase_masks)

ACT, PAIRS, LOSS = range(3)
"""Where act_route_command starts: from the controller; from the pairs (their buffers were too
small); from the losses (the broker's uniforms ran short). After HEARD_FULL (a listener's pool
was full) the batch itself takes the deliveries from out[FIRST] on (RobotBatch.take)."""
DONE, PAIRS_FULL, UNIFORMS_SHORT, HEARD_FULL = range(4)
"""act_route_command's results."""
COUNT, FIRST, REJECTED, LOST, BROADCASTS = range(5)
"""act_route_command's out entries: deliveries (pairs in range, then those kept), the next
delivery to take, rejections, deliveries lost, broadcasts."""


@kernel(depends=(behaviour, broker_core, controller, medea, sensors))
def act_route_command(stage: int, observed: bool, tick: int, route: bool, sums: np.ndarray,
                      n_obstacle: int, robot_max_speed: float, robot_max_turn: float,
                      genomes: np.ndarray, readings: np.ndarray,
                      previous_t: np.ndarray, previous_r: np.ndarray, actions: np.ndarray,
                      evaluating: np.ndarray, n_sensors: int, remaining: np.ndarray,
                      credited: np.ndarray, due: np.ndarray, counts: np.ndarray,
                      positions: np.ndarray, listening: np.ndarray, comm_range: float,
                      senders: np.ndarray, receivers: np.ndarray, generation: np.ndarray,
                      fitness: np.ndarray, pair_generation: np.ndarray, pair_fitness: np.ndarray,
                      pair_genomes: np.ndarray, local_of: np.ndarray, heard_sender: np.ndarray,
                      heard_generation: np.ndarray, heard_fitness: np.ndarray,
                      heard_genome: np.ndarray, heard_n: np.ndarray, n_genes: int,
                      heading: np.ndarray, max_speed: float, max_turn: float, v_t_min: float,
                      velocities: np.ndarray, alive: np.ndarray, start_tick: np.ndarray,
                      every: int, broadcasting: np.ndarray, burst: bool, draws: int,
                      link_states: np.ndarray, link_attempted: np.ndarray,
                      uniforms: np.ndarray, cursor: np.ndarray, loss_params: np.ndarray,
                      dropped: np.ndarray, lost_senders: np.ndarray, lost_receivers: np.ndarray,
                      tally: np.ndarray, out: np.ndarray) -> int:
    """observe unless `observed` (the behaviour sums), act and advance (the robots' arrays,
    RobotBatch's); with `route`, the broadcasts of the evaluating robots paired with the
    listening robots in range (sender-major, the rows route() would deliver: receivers, senders,
    and the senders' generation, fitness and genome gathered into pair_*); when the loss model
    draws (`draws` uniforms a delivery, the broker's), those lost moved out to lost_* and the
    rest kept in order; the broadcasts, deliveries and losses added to `tally` (the broker's
    counts); the deliveries kept taken by hear (rejections added to counts[2]); then the
    commands as velocities (World.command). Returns DONE, PAIRS_FULL, UNIFORMS_SHORT or
    HEARD_FULL (out: COUNT, FIRST, REJECTED, LOST)."""
    if stage == ACT:
        if not observed:
            observe(sums, credited, readings, n_sensors, n_obstacle, robot_max_speed,
                    robot_max_turn)
        act(genomes, readings, previous_t, previous_r, actions, evaluating, n_sensors)
        counts[0], counts[1] = advance(remaining, evaluating, credited, due)
        out[COUNT] = 0
        out[FIRST] = 0
        out[REJECTED] = 0
        out[LOST] = 0
        out[BROADCASTS] = phase_masks(tick, evaluating, alive, start_tick, every, broadcasting,
                                      listening)
        if not route:
            return DONE
    if stage <= PAIRS:
        count = in_range_pairs(broadcasting, positions, listening, comm_range, senders, receivers)
        if count < 0:
            return PAIRS_FULL
        for d in range(count):
            s = senders[d]
            pair_generation[d] = generation[s]
            pair_fitness[d] = fitness[s]
            pair_genomes[d, :] = genomes[s]
        out[COUNT] = count
    if stage <= LOSS:
        count = out[COUNT]
        if draws > 0 and count > 0:
            c = cursor[0]
            if c + count * draws > uniforms.shape[0]:
                return UNIFORMS_SHORT
            cursor[0] = c + count * draws
            lost = drops(burst, link_states, link_attempted, tick, senders[:count],
                         receivers[:count], uniforms[c:c + count * draws], loss_params[0],
                         loss_params[1], dropped[:count])
            kept = 0
            for d in range(count):
                if dropped[d]:
                    lost_senders[d - kept] = senders[d]
                    lost_receivers[d - kept] = receivers[d]
                    continue
                senders[kept] = senders[d]
                receivers[kept] = receivers[d]
                pair_generation[kept] = pair_generation[d]
                pair_fitness[kept] = pair_fitness[d]
                pair_genomes[kept, :] = pair_genomes[d]
                kept += 1
            out[COUNT] = kept
            out[LOST] = lost
        tally[0] += out[BROADCASTS]
        tally[1] += out[COUNT]
        tally[2] += out[LOST]
    count = out[COUNT]
    if count > 0:
        full, rejected = hear(local_of, receivers[:count], senders[:count],
                              pair_generation[:count], pair_fitness[:count], pair_genomes[:count],
                              evaluating, heard_sender, heard_generation, heard_fitness,
                              heard_genome, heard_n, out[FIRST], n_genes)
        out[REJECTED] += rejected
        if full >= 0:
            out[FIRST] = full
            return HEARD_FULL
    counts[2] += out[REJECTED]
    command_velocities(actions, heading, max_speed, max_turn, v_t_min, velocities)
    return DONE


class CompiledTick:
    """The middle of an inline tick (the module docstring) for the cores of one Simulation."""

    def __init__(self, robots: RobotBatch, broker: Broker, world: World) -> None:
        if not robots.compiled:
            raise ValueError("the compiled tick needs a compiled RobotBatch")
        self.robots, self.broker, self.world = robots, broker, world
        self.route = broker.direct
        self._out = np.zeros(5, dtype=np.int64)
        self._routed = Deliveries.empty(robots.n_genes)
        self._allocate(4 * world.n)

    def _allocate(self, pairs: int) -> None:
        self._senders = np.zeros(pairs, dtype=np.int64)
        self._receivers = np.zeros(pairs, dtype=np.int64)
        self._generation = np.zeros(pairs, dtype=np.int64)
        self._fitness = np.zeros(pairs)
        self._genomes = np.zeros((pairs, self.robots.n_genes))
        self._dropped = np.zeros(pairs, dtype=np.bool_)
        self._lost_senders = np.zeros(pairs, dtype=np.int64)
        self._lost_receivers = np.zeros(pairs, dtype=np.int64)
        self._bind()

    def _bind(self) -> None:
        """act_route_command's arguments after `stage` and `observed` (arrays the cores update in
        place; bound again when the pair buffers, the robots' pools or the broker's uniforms are
        replaced by larger ones)."""
        r, w, b = self.robots, self.world, self.broker
        c = w.config
        self._pools, self._uniforms = r.heard_sender, b.uniforms
        self._args = (
            self.route, r.behaviour, OBSTACLE.width, r.max_speed, r.max_turn, r.genomes, w.readings,
            r.previous_t, r.previous_r, r.actions, r.evaluating, r.n_sensors, r.remaining,
            r.credited, r.due, r.counts, w.positions,
            r.receiving, self.broker.config.range, self._senders, self._receivers,
            r.generation, r.fitness, self._generation, self._fitness, self._genomes, r.local_of,
            r.heard_sender, r.heard_generation, r.heard_fitness, r.heard_genome, r.heard_n,
            r.n_genes, w.heading, c.max_speed, w.max_turn, w.v_t_min, w.velocities, r.alive,
            r.start_tick, r.every, r.broadcasting, b.burst, b.draws, b.link_states,
            b.link_attempted, b.uniforms, b.cursor, b.loss_params, self._dropped,
            self._lost_senders, self._lost_receivers, b.counts, self._out)
        self._call = jit.bound(act_route_command, ACT, False, 0, *self._args)

    @property
    def deliveries(self) -> Deliveries:
        """The genomes delivered in the last run() (copies)."""
        if not self.route:
            return self._routed
        k = int(self._out[COUNT])
        return Deliveries(self._receivers[:k].copy(), self._senders[:k].copy(),
                          self._generation[:k].copy(), self._fitness[:k].copy(),
                          self._genomes[:k].copy())

    def run(self, tick: int) -> list[GenerationRecord]:
        """One tick up to pymunk's step: RobotBatch.begin, then act_route_command (or act and
        advance compiled, the broker in Python). Returns the generations finished."""
        r, w, b, out = self.robots, self.world, self.broker, self._out
        due = r.counts[1] > 0
        finished = r.begin(tick, w.readings, w.collected, behaviour=due)
        if r.heard_sender is not self._pools:
            self._bind()
        result = self._call(ACT, bool(due), tick, *self._args)
        while result == PAIRS_FULL or result == UNIFORMS_SHORT:
            if result == PAIRS_FULL:
                self._allocate(2 * self._senders.size)
                result = self._call(PAIRS, True, tick, *self._args)
            else:
                b.refill(int(out[COUNT]) * b.draws)
                if b.uniforms is not self._uniforms:
                    self._bind()
                result = self._call(LOSS, True, tick, *self._args)
        if not self.route:
            self._route_in_python(tick)
            return finished
        if b.draws:  # what route() leaves in lost_pairs
            k = int(out[LOST])
            if k or b.lost_pairs[0].size:
                b.lost_pairs = (self._lost_senders[:k].copy(), self._lost_receivers[:k].copy())
        if result == HEARD_FULL:  # the batch grows the pool and goes on from out[FIRST]
            k = int(out[COUNT])
            r.take((self._receivers[:k], self._senders[:k], self._generation[:k],
                    self._fitness[:k], self._genomes[:k]), int(out[FIRST]), int(out[REJECTED]))
            w.command(r.actions)
        return finished

    def _route_in_python(self, tick: int) -> None:
        r, w = self.robots, self.world
        d = self.broker.route(tick, r.broadcasting, r.generation, r.fitness, r.genomes,
                              w.positions, r.receiving, int(self._out[BROADCASTS]))
        if d.receivers.size:
            r.receive(d.receivers, d.senders, d.generations, d.fitness, d.genomes)
        self._routed = d
        w.command(r.actions)
