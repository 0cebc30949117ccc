//! Deployment limits: `check_shape` accepts a shape exactly when a controller loads a model of
//! that shape, and names the limit it breaks.

use hil_link::deploy::{Limit, Quantity};
use hil_link::{
    ActorShape, LimitError, Quant, WORKSPACE_STATE, WORKSPACE_WIDTH, check_shape, load_model,
};
use proptest::prelude::*;
use snn_core::{
    AlignedBuf, Architecture, Decoder, Encoder, NeuronKind, WeightFormat, random_spec_pop,
    with_architecture,
};

/// A random quantised model of `shape`, if a model file can express it at all.
fn model_bytes(shape: &ActorShape<'_>, seed: u64, format: WeightFormat) -> Option<Vec<u8>> {
    let mut spec = random_spec_pop(
        seed,
        shape.neuron,
        shape.obs_dim,
        shape.act_dim,
        [shape.enc_pop, shape.dec_pop],
        shape.hidden,
        2.0,
    );
    spec.timesteps = u8::try_from(shape.timesteps).ok()?;
    with_architecture(spec, shape.arch, seed)
        .to_bytes(format)
        .ok()
}

fn loads_on_a_controller(shape: &ActorShape<'_>, seed: u64, format: WeightFormat) -> bool {
    model_bytes(shape, seed, format)
        .is_some_and(|b| load_model(AlignedBuf::new(&b).bytes()).is_ok())
}

const HOPPER: ActorShape<'static> = ActorShape {
    neuron: NeuronKind::Lif,
    arch: Architecture::POPSAN,
    obs_dim: 11,
    act_dim: 3,
    enc_pop: 10,
    dec_pop: 10,
    hidden: &[256, 256],
    timesteps: 5,
};

#[test]
fn errors_name_the_quantity_the_limit_and_its_constant() {
    let e = check_shape(&ActorShape {
        hidden: &[256, 2048],
        ..HOPPER
    })
    .unwrap_err();
    assert_eq!(
        e,
        LimitError {
            quantity: Quantity::HiddenWidth(2),
            value: 2048,
            limit: Limit::WorkspaceWidth
        }
    );
    assert_eq!(
        e.to_string(),
        "hidden layer 2 is 2048 wide; a controller holds populations up to 1024 \
         (hil_link::WORKSPACE_WIDTH)"
    );
    let e = check_shape(&ActorShape {
        hidden: &[256, 9000],
        ..HOPPER
    })
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "hidden layer 2 is 9000 wide; a model file holds populations up to 8192 \
         (snn_core::model::MAX_WIDTH)"
    );
    let e = check_shape(&ActorShape {
        timesteps: 0,
        ..HOPPER
    })
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "the model runs 0 timesteps per inference; it must be at least 1"
    );
}

#[test]
fn state_words_are_counted_as_the_workspace_lays_them_out() {
    // DN keeps 3 words per neuron, the encoder 2 per neuron: 2·1 + 3·(1000 + 1000 + 720 + 10)
    // is exactly the controller's 8192 words.
    let exact = ActorShape {
        neuron: NeuronKind::Dn,
        arch: Architecture::POPSAN,
        obs_dim: 1,
        act_dim: 1,
        enc_pop: 1,
        dec_pop: 10,
        hidden: &[1000, 1000, 720],
        timesteps: 5,
    };
    assert_eq!(2 + 3 * (1000 + 1000 + 720 + 10), WORKSPACE_STATE);
    assert_eq!(check_shape(&exact), Ok(()));
    assert!(loads_on_a_controller(&exact, 1, WeightFormat::I8));
    let over = ActorShape {
        hidden: &[1000, 1000, 721],
        ..exact
    };
    assert_eq!(
        check_shape(&over),
        Err(LimitError {
            quantity: Quantity::StateWords,
            value: WORKSPACE_STATE + 3,
            limit: Limit::WorkspaceState
        })
    );
    assert!(!loads_on_a_controller(&over, 1, WeightFormat::I8));
    // The current encoder also keeps the first layer's currents: 1000 more words.
    let current = ActorShape {
        arch: Architecture {
            encoder: Encoder::Current,
            ..Architecture::POPSAN
        },
        hidden: &[1000, 1000, 720 - 334],
        ..exact
    };
    assert_eq!(2 + 1000 + 3 * (1000 + 1000 + 386 + 10), WORKSPACE_STATE - 2);
    assert_eq!(check_shape(&current), Ok(()));
    assert!(loads_on_a_controller(&current, 1, WeightFormat::I8));
    let over = ActorShape {
        hidden: &[1000, 1000, 720 - 333],
        ..current
    };
    assert_eq!(
        check_shape(&over),
        Err(LimitError {
            quantity: Quantity::StateWords,
            value: WORKSPACE_STATE + 1,
            limit: Limit::WorkspaceState
        })
    );
    assert!(!loads_on_a_controller(&over, 1, WeightFormat::I8));
    // The widest population a controller holds, exactly.
    let widest = ActorShape {
        hidden: &[WORKSPACE_WIDTH],
        ..HOPPER
    };
    assert_eq!(check_shape(&widest), Ok(()));
}

#[test]
fn quant_is_the_quantised_weight_formats() {
    assert_eq!(WeightFormat::from(Quant::I16), WeightFormat::I16);
    assert_eq!(WeightFormat::from(Quant::I8), WeightFormat::I8);
}

fn neuron() -> impl Strategy<Value = NeuronKind> {
    prop_oneof![
        Just(NeuronKind::Lif),
        Just(NeuronKind::Clif),
        Just(NeuronKind::Dn)
    ]
}

/// Sizes around every limit: mostly valid, with zeros and values just past each bound.
fn shape_sizes() -> impl Strategy<Value = (NeuronKind, [usize; 5], Vec<usize>)> {
    let width = prop_oneof![4 => 1usize..=64, 1 => Just(0usize), 3 => 1000usize..=1030];
    let tiny = || proptest::collection::vec(1usize..=8, 0..=3);
    let hidden = prop_oneof![
        3 => proptest::collection::vec(width, 0..=7),
        // One layer around snn-core's MAX_WIDTH, between small ones so the model stays small.
        1 => (tiny(), 8190usize..=8194, tiny()).prop_map(|(mut a, w, b)| {
            a.push(w);
            a.extend(b);
            a
        }),
    ];
    (
        neuron(),
        prop_oneof![6 => 1usize..=8, 1 => Just(0usize), 1 => 254usize..=257],
        prop_oneof![6 => 1usize..=12, 1 => Just(0usize), 3 => 120usize..=140],
        prop_oneof![6 => 1usize..=4, 1 => Just(0usize), 2 => 30usize..=34],
        prop_oneof![6 => 1usize..=10, 1 => Just(0usize), 2 => 60usize..=66],
        prop_oneof![6 => 1usize..=10, 1 => Just(0usize), 2 => 60usize..=66],
        hidden,
    )
        .prop_map(|(neuron, t, obs, act, enc, dec, hidden)| {
            (neuron, [t, obs, act, enc, dec], hidden)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn check_shape_accepts_exactly_what_a_controller_loads(
        (neuron, [timesteps, obs_dim, act_dim, enc_pop, dec_pop], hidden) in shape_sizes(),
        seed in any::<u64>(),
        i8 in any::<bool>(),
        current in any::<bool>(),
        intra in any::<bool>(),
        decoder in prop_oneof![Just(Decoder::Rate), Just(Decoder::LastMem), Just(Decoder::MaxMem)],
    ) {
        let encoder = if current { Encoder::Current } else { Encoder::Spike };
        let arch = Architecture { encoder, decoder, intra, ..Architecture::POPSAN };
        let shape = ActorShape { neuron, arch, obs_dim, act_dim, enc_pop, dec_pop, hidden: &hidden, timesteps };
        let widths: Vec<usize> = std::iter::once(obs_dim * enc_pop)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(act_dim * dec_pop))
            .collect();
        let synapses: usize = widths.windows(2).map(|w| w[0] * w[1]).sum();
        // Keeps every case's model in memory and time bounds; the strategy makes this rare.
        prop_assume!(synapses <= 12_000_000);
        let format = if i8 { WeightFormat::I8 } else { WeightFormat::I16 };
        let checked = check_shape(&shape);
        prop_assert_eq!(
            checked.is_ok(),
            loads_on_a_controller(&shape, seed, format),
            "{:?}: {:?}", shape, checked
        );
    }
}
