//! Energy per inference estimated from measured activity (Merolla et al. style accounting).

use crate::network::Counters;

/// Energy constants: one accumulate per synaptic operation, one MAC per dense-ANN weight (and
/// per weight of the current encoder's dense first layer, which the spiking actor itself runs).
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
            snn_nj: (c.sops as f64 * self.pj_per_sop + c.macs as f64 * self.pj_per_mac) / 1000.0,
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
    /// Spiking actor: SOPs × energy per SOP, plus its own MACs (current encoder) × energy per MAC.
    pub snn_nj: f64,
    /// Dense ANN actor: MACs × energy per MAC.
    pub ann_nj: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spiking_actors_own_macs_cost_what_an_ann_mac_costs() {
        let c = Counters {
            sops: 10_000,
            macs: 1_100,
            dense_macs: 70_000,
            ..Counters::default()
        };
        let e = EnergyModel::PAPER.estimate(&c);
        // 10 000 · 0.077 pJ + 1 100 · 3.97 pJ = 770 + 4 367 pJ; 70 000 · 3.97 pJ = 277 900 pJ.
        assert!((e.snn_nj - 5.137).abs() < 1e-9, "{}", e.snn_nj);
        assert!((e.ann_nj - 277.9).abs() < 1e-9, "{}", e.ann_nj);
    }
}
