//! The frame codec on any datagram: never a panic; the list decoder and the visitor agree;
//! every message it decodes encodes to a frame that decodes to the same bytes again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rcaapf_mav::codec::{self, DecodeError, Frame};

fuzz_target!(|data: &[u8]| {
    let mut frames: Vec<Frame> = Vec::new();
    let mut errors: Vec<DecodeError> = Vec::new();
    codec::decode_datagram(data, &mut frames, &mut errors);
    let (mut visited, mut visit_errors) = (0usize, 0usize);
    codec::visit_datagram_where(
        data,
        |_| true,
        |_, _, _| visited += 1,
        |_| visit_errors += 1,
    );
    assert_eq!((visited, visit_errors), (frames.len(), errors.len()));
    for f in &frames {
        assert!(f.raw.end <= data.len() && f.raw.start < f.raw.end);
        let Ok(m) = &f.message else { continue };
        let once = codec::encode_v2(m, f.header.system_id, f.header.component_id, 7);
        let (mut again, mut again_errors) = (Vec::new(), Vec::new());
        codec::decode_datagram(&once, &mut again, &mut again_errors);
        assert!(
            again_errors.is_empty(),
            "{again_errors:?} re-decoding {m:?}"
        );
        assert_eq!(again.len(), 1);
        let m2 = again[0].message.as_ref().expect("re-decoded message");
        let twice = codec::encode_v2(m2, f.header.system_id, f.header.component_id, 7);
        assert_eq!(once, twice, "{m:?} and {m2:?} encode differently");
    }
});
