//! Named methods: the rows of the paper's tables as presets of actor and target.

use crate::config::{ActorKind, TargetKind};

/// A method of the paper's Table 1 (or a control), by the name sweeps and tables use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// TD3 with an ANN actor and its Polyak target.
    Td3,
    /// Proxy target on an ANN actor (the paper's Fig. 5(b) control).
    PnAnn,
    /// Vanilla spiking actor, LIF neurons, Polyak target.
    Lif,
    /// Vanilla spiking actor, CLIF neurons (the pop-SAN row's neuron), Polyak target.
    Clif,
    /// Vanilla spiking actor, DN neurons (the MDC-SAN row's neuron), Polyak target.
    Dn,
    /// Proxy target, LIF neurons.
    PtLif,
    /// Proxy target, CLIF neurons.
    PtClif,
    /// Proxy target, DN neurons.
    PtDn,
    /// pop-SAN as published (Polyak target).
    PopSan,
    /// MDC-SAN as published (Polyak target).
    MdcSan,
    /// ILC-SAN as published (Polyak target).
    IlcSan,
    /// pop-SAN's actor with the proxy target.
    PtPopSan,
    /// MDC-SAN's actor with the proxy target.
    PtMdcSan,
    /// ILC-SAN's actor with the proxy target.
    PtIlcSan,
}

impl Method {
    /// Every method, in the paper's table order.
    pub const ALL: [Method; 14] = [
        Method::Td3,
        Method::PnAnn,
        Method::Lif,
        Method::Clif,
        Method::Dn,
        Method::PopSan,
        Method::MdcSan,
        Method::IlcSan,
        Method::PtLif,
        Method::PtClif,
        Method::PtDn,
        Method::PtPopSan,
        Method::PtMdcSan,
        Method::PtIlcSan,
    ];

    /// The name used in plans, run ids and tables.
    pub const fn name(self) -> &'static str {
        match self {
            Method::Td3 => "td3",
            Method::PnAnn => "pn-ann",
            Method::Lif => "lif",
            Method::Clif => "clif",
            Method::Dn => "dn",
            Method::PtLif => "pt-lif",
            Method::PtClif => "pt-clif",
            Method::PtDn => "pt-dn",
            Method::PopSan => "pop-san",
            Method::MdcSan => "mdc-san",
            Method::IlcSan => "ilc-san",
            Method::PtPopSan => "pt-pop-san",
            Method::PtMdcSan => "pt-mdc-san",
            Method::PtIlcSan => "pt-ilc-san",
        }
    }

    /// The method called `name`, if there is one.
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The actor and target the preset trains.
    pub const fn preset(self) -> (ActorKind, TargetKind) {
        match self {
            Method::Td3 => (ActorKind::Ann, TargetKind::Polyak),
            Method::PnAnn => (ActorKind::Ann, TargetKind::Proxy),
            Method::Lif => (ActorKind::Lif, TargetKind::Polyak),
            Method::Clif => (ActorKind::Clif, TargetKind::Polyak),
            Method::Dn => (ActorKind::Dn, TargetKind::Polyak),
            Method::PtLif => (ActorKind::Lif, TargetKind::Proxy),
            Method::PtClif => (ActorKind::Clif, TargetKind::Proxy),
            Method::PtDn => (ActorKind::Dn, TargetKind::Proxy),
            Method::PopSan => (ActorKind::PopSan, TargetKind::Polyak),
            Method::MdcSan => (ActorKind::MdcSan, TargetKind::Polyak),
            Method::IlcSan => (ActorKind::IlcSan, TargetKind::Polyak),
            Method::PtPopSan => (ActorKind::PopSan, TargetKind::Proxy),
            Method::PtMdcSan => (ActorKind::MdcSan, TargetKind::Proxy),
            Method::PtIlcSan => (ActorKind::IlcSan, TargetKind::Proxy),
        }
    }

    /// The method a trained configuration belongs to.
    pub fn of(actor: ActorKind, target: TargetKind) -> Method {
        Method::ALL
            .into_iter()
            .find(|m| m.preset() == (actor, target))
            .expect("every actor and target pair is a method")
    }
}

/// The tasks in the order of the paper's table columns.
pub const PAPER_TASKS: [&str; 5] = [
    "InvertedDoublePendulum-v4",
    "Ant-v4",
    "HalfCheetah-v4",
    "Hopper-v4",
    "Walker2d-v4",
];

/// A task's column in the paper's tables (unknown tasks after them).
pub fn task_rank(env: &str) -> usize {
    PAPER_TASKS
        .iter()
        .position(|t| *t == env)
        .unwrap_or(PAPER_TASKS.len())
}
