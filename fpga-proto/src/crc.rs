//! CRC-32C (Castagnoli), the checksum of every header and payload on the link.
//!
//! The catalogue definition is [`crc::CRC_32_ISCSI`] (poly 0x1EDC6F41, reflected, init and xorout
//! 0xFFFFFFFF, check value 0xE3069283). With the `std` feature the bytes go through `crc-fast`,
//! which uses the CPU's carry-less multiply and CRC instructions (SSE4.2/PCLMULQDQ/VPCLMULQDQ on
//! x86_64, PMULL on aarch64) and keeps up with the ~5 GB/s link; without `std` (the firmware's
//! `no_std` build) the table-driven `crc` crate computes the same value. Tests check that both agree.

/// The table-driven CRC-32C from the `crc` crate's catalogue (16-entry slicing table).
pub const CASTAGNOLI: crc::Crc<u32, crc::Table<16>> =
    crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISCSI);

/// CRC-32C of `data` with the fastest implementation this build has.
#[inline]
pub fn crc32c(data: &[u8]) -> u32 {
    #[cfg(feature = "std")]
    {
        // `crc-fast` returns the 32-bit value in a u64; the truncation is exact.
        crc_fast::checksum(crc_fast::CrcAlgorithm::Crc32Iscsi, data) as u32
    }
    #[cfg(not(feature = "std"))]
    {
        crc32c_table(data)
    }
}

/// CRC-32C of the concatenation of `parts`, without joining them.
#[inline]
pub fn crc32c_parts(parts: &[&[u8]]) -> u32 {
    #[cfg(feature = "std")]
    {
        let mut d = crc_fast::Digest::new(crc_fast::CrcAlgorithm::Crc32Iscsi);
        for p in parts {
            d.update(p);
        }
        d.finalize() as u32
    }
    #[cfg(not(feature = "std"))]
    {
        crc32c_parts_table(parts)
    }
}

/// [`crc32c_parts`] through the table-driven `crc` crate.
pub fn crc32c_parts_table(parts: &[&[u8]]) -> u32 {
    let mut d = CASTAGNOLI.digest();
    for p in parts {
        d.update(p);
    }
    d.finalize()
}

/// CRC-32C of `A` followed by `data`, given `prev = crc32c(A)`: no need to read `A` again.
#[inline]
pub fn crc32c_continue(prev: u32, data: &[u8]) -> u32 {
    #[cfg(feature = "std")]
    {
        // The register after `A` is the CRC before its final inversion.
        let mut d = crc_fast::Digest::new_with_init_state(
            crc_fast::CrcAlgorithm::Crc32Iscsi,
            u64::from(!prev),
        );
        d.update(data);
        d.finalize() as u32
    }
    #[cfg(not(feature = "std"))]
    {
        crc32c_continue_table(prev, data)
    }
}

/// [`crc32c_continue`] through the table-driven `crc` crate.
pub fn crc32c_continue_table(prev: u32, data: &[u8]) -> u32 {
    // The `crc` crate takes the initial register unreflected; CRC-32C is a reflected algorithm.
    let mut d = CASTAGNOLI.digest_with_initial((!prev).reverse_bits());
    d.update(data);
    d.finalize()
}

/// CRC-32C of `data` through the table-driven `crc` crate (the reference implementation).
pub fn crc32c_table(data: &[u8]) -> u32 {
    CASTAGNOLI.checksum(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_matches_catalogue() {
        // The catalogue's check value: CRC of the ASCII digits "123456789".
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c_table(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn fast_and_table_agree_on_all_lengths_and_offsets() {
        let data: Vec<u8> = (0..5000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for len in (0..300).chain([1023, 1024, 1025, 4095, 4096, 4097, 5000 - 7]) {
            for off in [0usize, 1, 3, 7] {
                if off + len <= data.len() {
                    let s = &data[off..off + len];
                    assert_eq!(crc32c(s), crc32c_table(s), "len {len} offset {off}");
                    let (a, b) = s.split_at(len / 3);
                    assert_eq!(
                        crc32c_parts(&[a, b]),
                        crc32c_table(s),
                        "parts, len {len} offset {off}"
                    );
                    assert_eq!(
                        crc32c_continue(crc32c(a), b),
                        crc32c_table(s),
                        "continue, len {len}"
                    );
                    assert_eq!(
                        crc32c_continue_table(crc32c_table(a), b),
                        crc32c_table(s),
                        "table continue"
                    );
                }
            }
        }
    }
}
