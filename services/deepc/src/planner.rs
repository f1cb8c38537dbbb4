//! The upper-layer node's logic, without I/O: ticks, region reports and
//! forecasts in; plans to publish and windows to save out. The Zenoh loop
//! of [`crate::run`] only feeds it.

use std::collections::BTreeMap;

use amod_bus::{Assembler, Rejections, Slot};
use amod_proto::v1::{DemandForecast, RegionReport, Tick, TransferPlan};

use crate::data::{CollectedData, Step};
use crate::solve::{deepc_plan, random_plan};
use crate::{ForecastSource, PlanRecord, PlannerConfig, PlannerMode, PlannerOutput, Window};

/// How many upper steps past the last released one a tick or forecast may
/// be for: the fleet sends them for the next step.
const STEPS_AHEAD: u64 = 12;

/// Entries a per-step map holds at most (forecasts, warm-up flags).
const STEPS_HELD: usize = 32;

/// Everything the planner reacts to (admitted by its [`amod_bus::Inbox`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A tick of the clock.
    Tick(Tick),
    /// A region report, with the region its key names.
    Report {
        /// The region of the key it came on.
        key_region: Option<u32>,
        /// The report.
        report: RegionReport,
    },
    /// A demand forecast.
    Forecast(DemandForecast),
    /// The wait for the forecast of this step is over
    /// ([`FORECAST_GRACE`] after its reports were in).
    ForecastOverdue(u64),
}

/// What the node has to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish a plan on `plan`.
    Publish(TransferPlan),
    /// Keep the rolling window (in the window file, if there is one).
    SaveWindow(Window),
    /// Append the DeePC instance just solved to the instance record
    /// ([`DeepcSettings::instances_file`](crate::DeepcSettings)).
    RecordInstance(Box<crate::Instance>),
    /// Say at WARN what keeps the planner from planning as it should.
    Warn(Notice),
}

/// What keeps DeePC from planning: said once at WARN, never silent.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Notice {
    /// The plan for `step` was made without a forecast (nobody moves): the
    /// `DemandForecast` with `step` = `step` never came. `held` names the
    /// steps of the forecasts that did come and wait unused.
    ForecastMissing {
        /// The step planned.
        step: u64,
        /// Steps of the forecasts held.
        held: Vec<u64>,
    },
    /// The reports of `step` from the regions `missing` never came, and a
    /// later step is complete: the step is given up, DeePC's past starts
    /// again.
    ReportsMissing {
        /// The step given up.
        step: u64,
        /// The regions whose report is missing.
        missing: Vec<u32>,
    },
    /// DeePC has fewer than `T_ini` past steps: the plan for `step` (and
    /// every one until the past is full) moves nobody.
    PastTooShort {
        /// The step planned.
        step: u64,
        /// Past steps recorded.
        have: usize,
        /// `T_ini`.
        need: usize,
    },
}

impl std::fmt::Display for Notice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::ForecastMissing { step, held } => {
                write!(
                    f,
                    "no DemandForecast with step = {step} came on `forecast`: the plan for step {step} \
                     moves nobody (status FAILED). A forecast's step is the first step it predicts, \
                     the tick's upper_step + 1 (docs/protocol.md)"
                )?;
                if !held.is_empty() {
                    write!(f, "; forecasts held for steps {held:?} only")?;
                }
                write!(
                    f,
                    ". Without a forecaster, start amod-deepc with --history-forecast"
                )
            }
            Self::ReportsMissing { step, missing } => write!(
                f,
                "the reports of upper step {step} from regions {missing:?} never came and a later \
                 step is complete: step {step} is given up, and DeePC's past starts again (a \
                 region node restarted within the step does not report it)"
            ),
            Self::PastTooShort { step, have, need } => write!(
                f,
                "DeePC has {have} of the T_ini = {need} past upper steps it plans from: the plan \
                 for step {step} moves nobody (status FAILED), and so will every plan until {need} \
                 steps are recorded. A fleet gives them with its warm-up: Tick.warmup = true for \
                 the run's first T_ini upper steps (docs/protocol.md); or a gap in the steps \
                 started the past again"
            ),
        }
    }
}

/// How long the node waits, after a step's reports are all in, for the
/// forecast its plan needs before it plans without one (nobody moves) and
/// says so: the fleet publishes the forecast before the tick whose reports
/// complete the step, so it is late only when it does not come.
pub const FORECAST_GRACE: std::time::Duration = std::time::Duration::from_secs(5);

/// The region reports of one upper step.
#[derive(Debug, Default)]
struct StepReports {
    by_region: BTreeMap<u32, RegionReport>,
    regions: usize,
}

impl Slot for StepReports {
    fn is_complete(&self) -> bool {
        self.regions > 0 && self.by_region.len() >= self.regions
    }
}

/// The upper-layer node: feed it messages, carry out the actions it returns.
#[derive(Debug)]
pub struct Planner {
    config: PlannerConfig,
    /// Upper steps waiting for their reports.
    steps: Assembler<StepReports>,
    /// Forecasts by the first step they cover.
    forecasts: BTreeMap<u64, DemandForecast>,
    /// Whether the tick that ends each upper step belongs to a warm-up.
    warmup_at: BTreeMap<u64, bool>,
    window: Window,
    /// The run's seed, from the last tick.
    seed: u64,
    output: PlannerOutput,
    /// The step to plan without its forecast (the wait for it given up).
    forecast_given_up: Option<u64>,
    /// The short past has been said (again once the past was full).
    said_short_past: bool,
    /// The active-set solver's warm start, from step to step.
    warm: amod_deepc_core::WarmStart,
    rejections: Rejections,
}

impl Planner {
    /// A planner resuming from `window` (the default one to start afresh);
    /// refusals are counted in `rejections`.
    pub fn new(config: PlannerConfig, mut window: Window, rejections: Rejections) -> Self {
        window.fleet = config.fleet.clone();
        Self {
            output: PlannerOutput {
                data: CollectedData::new(&config.scenario, config.regions, config.step_s),
                plans: 0,
                log: Vec::new(),
                rejected: BTreeMap::new(),
                steps_lost: 0,
                plan_latency_us: Vec::new(),
                fallbacks: 0,
            },
            warm: amod_deepc_core::WarmStart::default(),
            forecast_given_up: None,
            said_short_past: false,
            steps: Assembler::after(window.last_step),
            forecasts: BTreeMap::new(),
            warmup_at: BTreeMap::new(),
            window,
            seed: 0,
            config,
            rejections,
        }
    }

    /// The run of the window resumed from (0 for none, or afresh).
    pub fn window_epoch(&self) -> u64 {
        self.window.epoch
    }

    /// Everything recorded so far (refusals included).
    pub fn output(&self) -> PlannerOutput {
        PlannerOutput {
            rejected: self.rejections.snapshot(),
            ..self.output.clone()
        }
    }

    /// The steps recorded so far (the data a `--record` file keeps).
    pub fn recorded(&self) -> &CollectedData {
        &self.output.data
    }

    /// Consumes the planner: everything it recorded.
    pub fn into_output(self) -> PlannerOutput {
        PlannerOutput {
            rejected: self.rejections.snapshot(),
            ..self.output
        }
    }

    /// A tick from the clock; returns every action now due.
    pub fn on_tick(&mut self, tick: &Tick) -> Vec<Action> {
        self.take_tick(tick);
        self.drain()
    }

    /// A region report, from the key of region `key_region`; returns every
    /// action now due.
    pub fn on_report(&mut self, key_region: Option<u32>, report: RegionReport) -> Vec<Action> {
        self.take_report(key_region, report);
        self.drain()
    }

    /// A demand forecast; returns every action now due.
    pub fn on_forecast(&mut self, forecast: DemandForecast) -> Vec<Action> {
        self.take_forecast(forecast);
        self.drain()
    }

    /// Takes one input in hand without acting on it (see
    /// [`next_actions`](Self::next_actions)).
    pub fn take(&mut self, input: Input) {
        match input {
            Input::Tick(tick) => self.take_tick(&tick),
            Input::Report { key_region, report } => self.take_report(key_region, report),
            Input::Forecast(forecast) => self.take_forecast(forecast),
            Input::ForecastOverdue(step) => self.give_up_forecast(step),
        }
    }

    /// Takes a tick without acting on it (see [`next_actions`](Self::next_actions)).
    pub fn take_tick(&mut self, tick: &Tick) {
        self.seed = tick.run_seed;
        if tick.upper_due {
            if self.too_far(tick.upper_step, self.warmup_at.len()) {
                self.rejections
                    .count("clock: upper step too far ahead, or too many held");
                return;
            }
            self.warmup_at.insert(tick.upper_step, tick.warmup);
        }
    }

    /// Whether a step's message must be refused so that what the planner
    /// holds stays bounded whatever peers send: a step more than
    /// [`STEPS_AHEAD`] past the last released one, or one more entry in a
    /// map already holding [`STEPS_HELD`].
    fn too_far(&self, step: u64, held: usize) -> bool {
        let released = self.steps.released();
        (released > 0 && step.saturating_sub(released) > STEPS_AHEAD) || held >= STEPS_HELD
    }

    /// Takes a region report without acting on it. The first report of a
    /// region and step wins; reports of steps over are ignored.
    pub fn take_report(&mut self, key_region: Option<u32>, report: RegionReport) {
        let regions = self.config.regions;
        if report.region as usize >= regions || key_region != Some(report.region) {
            self.rejections
                .count("region/*/report: unknown region or key mismatch");
            return;
        }
        let slot = match self.steps.slot(report.step) {
            Ok(slot) => slot,
            Err(amod_bus::Refused::Stale) => return,
            Err(refused) => {
                self.rejections
                    .count(format!("region/*/report: {}", refused.reason()));
                return;
            }
        };
        tracing::debug!(step = report.step, region = report.region, "report");
        slot.regions = regions;
        slot.by_region.entry(report.region).or_insert(report);
    }

    /// Takes a demand forecast without acting on it (the first one for a
    /// step wins).
    pub fn take_forecast(&mut self, forecast: DemandForecast) {
        if forecast.regions as usize != self.config.regions {
            self.rejections.count("forecast: another number of regions");
            return;
        }
        if self.too_far(forecast.step, self.forecasts.len()) {
            self.rejections
                .count("forecast: step too far ahead, or too many held");
            return;
        }
        tracing::debug!(step = forecast.step, "forecast");
        self.forecasts.entry(forecast.step).or_insert(forecast);
    }

    /// Every action now due, in order.
    fn drain(&mut self) -> Vec<Action> {
        let mut actions = Vec::new();
        while let Some(next) = self.next_actions() {
            actions.extend(next);
        }
        actions
    }

    /// The actions of the next step that can be taken now (a step given up,
    /// or a step recorded and the next one planned), `None` when nothing
    /// more can be done yet. One step at a time, so that a node publishes
    /// each plan as soon as it is made (a DeePC solve takes time).
    pub fn next_actions(&mut self) -> Option<Vec<Action>> {
        let (step, reports) = self.steps.oldest()?;
        // Once a later step is complete, what this one still lacks will not
        // come: live, it was lost; in lockstep, the fleet went on without it
        // (it waits for the plan made from this step's reports, so a later
        // step completes only after it gave up: a region node that restarted
        // in the middle of the step, for one, does not report it).
        let overtaken = self.steps.overtaken(step);
        if !reports.is_complete() {
            if !overtaken {
                return None;
            }
            let missing = (0..self.config.regions as u32)
                .filter(|r| !reports.by_region.contains_key(r))
                .collect();
            self.steps.take(step);
            self.window.past.clear();
            self.window.next_u = None;
            self.window.last_step = step;
            self.warmup_at.retain(|&s, _| s > step);
            self.output.steps_lost += 1;
            return Some(vec![
                Action::Warn(Notice::ReportsMissing { step, missing }),
                Action::SaveWindow(self.window.clone()),
            ]);
        }
        // The tick is needed to know who plans; in live mode a lost tick is
        // inferred from the next one seen.
        let warmup = self.warmup_at.range(step..).next().map(|(_, &w)| w)?;
        if self.config.warmup_only && !warmup {
            // The warm-up is over: the policy under test has no upper layer.
            self.steps.clear();
            self.forecasts.clear();
            return None;
        }
        // DeePC needs the forecast of the next steps (one lost gives a failed
        // plan, everybody stays: once a later step is complete, or after
        // FORECAST_GRACE, `give_up_forecast`).
        if self.waits_for_forecast(step, warmup) && !overtaken {
            return None;
        }
        let reports = self.steps.take(step)?;
        Some(self.plan_step(step, &reports.by_region, warmup))
    }

    /// Whether the plan made from step `step`'s reports waits for its
    /// forecast: DeePC plans it (not the warm-up's random plan) from a
    /// published forecast that has not come, and the wait is not given up.
    fn waits_for_forecast(&self, step: u64, warmup: bool) -> bool {
        let next = step.saturating_add(1);
        matches!(&self.config.mode, PlannerMode::Deepc(d)
            if d.forecast == ForecastSource::Published && !warmup)
            && !self.forecasts.contains_key(&next)
            && self.forecast_given_up != Some(next)
    }

    /// The step whose plan waits now for its forecast, and for nothing
    /// else (its reports are in, DeePC plans it from a published forecast).
    pub fn awaiting_forecast(&self) -> Option<u64> {
        let (step, reports) = self.steps.oldest()?;
        let warmup = *self.warmup_at.range(step..).next()?.1;
        (reports.is_complete() && self.waits_for_forecast(step, warmup))
            .then_some(step.saturating_add(1))
    }

    /// Gives up waiting for the forecast of `step`: the next
    /// [`next_actions`](Self::next_actions) plans it without one (nobody
    /// moves) and says so ([`Notice::ForecastMissing`]).
    pub fn give_up_forecast(&mut self, step: u64) {
        self.forecast_given_up = Some(step);
    }

    /// Records step `step` from its reports and plans step `step + 1`.
    fn plan_step(
        &mut self,
        step: u64,
        reports: &BTreeMap<u32, RegionReport>,
        warmup: bool,
    ) -> Vec<Action> {
        let next = step.saturating_add(1);
        let e = self.record_step(step, reports);
        let mut notices = Vec::new();
        let mut instance = None;
        let (parts, solved) = match self.deepc_settings(warmup) {
            None => (random_plan(self.seed, next, &e), false),
            Some(settings) => {
                let parts = self.solve(&settings, next, &e, &mut notices, &mut instance);
                (parts, true)
            }
        };
        if matches!(self.config.mode, PlannerMode::Random) {
            // Random mode keeps no window.
            self.window.past.clear();
        }
        self.warmup_at.retain(|&s, _| s > step);
        // Forecasts for steps already planned can never be used.
        self.forecasts.retain(|&s, _| s > next);
        let plan = transfer_plan(next, self.config.regions, &parts, solved);
        tracing::debug!(step = plan.step, status = ?parts.status, "plan made");
        self.output.plans += 1;
        self.output.log.push(PlanRecord {
            step: next,
            optimum: parts.u.clone(),
            status: parts.status,
            solve_us: parts.solve_us,
        });
        self.window.next_u = Some((parts.u, e));
        self.forecast_given_up = None;
        let mut actions: Vec<Action> = notices.into_iter().map(Action::Warn).collect();
        actions.extend([
            Action::Publish(plan),
            Action::SaveWindow(self.window.clone()),
        ]);
        actions.extend(instance.map(Action::RecordInstance));
        actions
    }

    /// Records step `step` from its reports (`u` what was planned for it,
    /// or everybody staying without a plan: docs/deepc.md) and returns its
    /// `e`, the empty vehicles at its end.
    fn record_step(&mut self, step: u64, reports: &BTreeMap<u32, RegionReport>) -> Vec<f64> {
        let r = self.config.regions;
        let window = &mut self.window;
        if window.last_step != 0 && step != window.last_step.saturating_add(1) {
            // A gap (steps that got no report at all, or a restart after
            // downtime): the past must be contiguous, and the plan made
            // for the step after the last one was never carried out here.
            tracing::warn!(
                step,
                last = window.last_step,
                "a gap in the steps: the DeePC past starts again"
            );
            window.past.clear();
            window.next_u = None;
        }
        let column = |f: fn(&RegionReport) -> u32| -> Vec<f64> {
            reports.values().map(|x| f(x) as f64).collect()
        };
        let e = column(|x| x.empty_vehicles);
        let (u, e_used) = window.next_u.take().unwrap_or_else(|| {
            let stay = (0..r * r)
                .map(|k| if k / r == k % r { e[k / r] } else { 0.0 })
                .collect();
            (stay, e.clone())
        });
        let recorded = Step {
            step,
            u,
            w_o: column(|x| x.requests_from),
            w_d: column(|x| x.requests_to),
            y: column(|x| x.answered),
            e: e_used,
        };
        self.output.data.steps.push(recorded.clone());
        window.past.push(recorded);
        window.last_step = step;
        e
    }

    /// The DeePC settings the next plan is solved with (none: a random
    /// plan, in random mode or during a warm-up); the past is cut to T_ini.
    fn deepc_settings(&mut self, warmup: bool) -> Option<crate::DeepcSettings> {
        match &self.config.mode {
            PlannerMode::Deepc(settings) => {
                let excess = self.window.past.len().saturating_sub(settings.t_ini);
                self.window.past.drain(..excess);
                Some(settings.clone()).filter(|_| !warmup)
            }
            PlannerMode::Random => None,
        }
    }

    /// The DeePC plan for step `next` from the past and `e`: says when the
    /// past is short or the forecast missing, and gives the instance to
    /// record when one is asked for.
    fn solve(
        &mut self,
        settings: &crate::DeepcSettings,
        next: u64,
        e: &[f64],
        notices: &mut Vec<Notice>,
        instance: &mut Option<Box<crate::Instance>>,
    ) -> crate::solve::PlanParts {
        let past = &self.window.past;
        if past.len() < settings.t_ini {
            if !std::mem::replace(&mut self.said_short_past, true) {
                notices.push(Notice::PastTooShort {
                    step: next,
                    have: past.len(),
                    need: settings.t_ini,
                });
            }
        } else {
            self.said_short_past = false;
        }
        let forecast = match settings.forecast {
            ForecastSource::Published => self.forecasts.remove(&next).unwrap_or_else(|| {
                notices.push(Notice::ForecastMissing {
                    step: next,
                    held: self.forecasts.keys().copied().collect(),
                });
                DemandForecast::default()
            }),
            ForecastSource::History => {
                crate::history_forecast(past, self.config.regions, settings.horizon, next)
            }
        };
        let plan = deepc_plan(settings, past, &forecast, e, &mut self.warm);
        self.output.fallbacks += u64::from(self.warm.fell_back);
        if settings.instances_file.is_some() && past.len() == settings.t_ini {
            *instance = Some(Box::new(crate::Instance {
                step: next,
                past: past.clone(),
                requests_from: forecast.requests_from.clone(),
                requests_to: forecast.requests_to.clone(),
                empty: e.to_vec(),
            }));
        }
        plan
    }
}

/// The plan for step `next` of `r` regions from the planner's answer:
/// whole vehicles of `u` (a solver's, allowing for its error, or `θ · e`,
/// exact).
fn transfer_plan(
    next: u64,
    r: usize,
    parts: &crate::solve::PlanParts,
    solved: bool,
) -> TransferPlan {
    TransferPlan {
        step: next,
        regions: r as u32,
        transfers: parts
            .u
            .iter()
            .map(|&u| {
                if solved {
                    amod_deepc_core::whole_vehicles(u)
                } else {
                    // θ · e is exact: no solver error to allow for.
                    (u + 1e-9).floor()
                }
            })
            .collect(),
        ratios: parts.theta.clone(),
        status: parts.status as i32,
        objective: parts.objective,
        optimum: parts.u.clone(),
        solve_time_us: parts.solve_us,
        // The node's loop stamps the run it serves.
        epoch: 0,
    }
}
