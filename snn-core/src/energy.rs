//! Energy per inference estimated from measured activity (Merolla et al. style accounting).

use crate::network::Counters;

/// Energy constants: one accumulate per synaptic operation, one MAC per dense-ANN weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnergyModel {
    /// Energy of one synaptic operation, pJ.
    pub pj_per_sop: f64,
    /// Energy of one dense multiply-accumulate, pJ.
    pub pj_per_mac: f64,
}

impl EnergyModel {
    /// The paper's final constants (v2, Table 2): 77 fJ/SOP, 3.97 pJ/MAC.
    pub const PAPER: EnergyModel = EnergyModel {
        pj_per_sop: 0.077,
        pj_per_mac: 3.97,
    };
    /// The main text's earlier pair: 77 fJ/SOP and 12.5 pJ per (MAC counted as one) FLOP.
    pub const PAPER_V1: EnergyModel = EnergyModel {
        pj_per_sop: 0.077,
        pj_per_mac: 12.5,
    };

    /// Estimated energies of one inference.
    pub fn estimate(&self, c: &Counters) -> Energy {
        Energy {
            snn_nj: c.sops as f64 * self.pj_per_sop / 1000.0,
            ann_nj: c.dense_macs as f64 * self.pj_per_mac / 1000.0,
        }
    }
}

impl Default for EnergyModel {
    fn default() -> Self {
        EnergyModel::PAPER
    }
}

/// Energy of one inference of the spiking actor and of a dense ANN of the same shape, nJ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Energy {
    /// Spiking actor: SOPs × energy per SOP.
    pub snn_nj: f64,
    /// Dense ANN actor: MACs × energy per MAC.
    pub ann_nj: f64,
}
