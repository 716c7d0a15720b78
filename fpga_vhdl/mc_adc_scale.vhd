-- mc_adc_scale: phase-current ADC codes to per-unit currents.
--
-- Bit-true twin of firmware_model/fpga/mc_adc_scale.py (class mc_adc_scale),
-- which documents the arithmetic and its error bound; the benches prove the
-- two equal (cocotb_tests/test_mc_adc_scale.py).
--
--   i_a = (adc_a - mc_adc_offset_c) * mc_adc_scale_c,   i_b likewise
--
-- Scaling and overflow: the difference is exact in mc_fix_sub_fmt of the
-- formats, the product exact; one rounding (HALF_UP) to mc_fmt_i_phase_c,
-- then SAT.
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 2 cycles,
-- one pair per clock.  Cycle 1: offset subtraction; cycle 2: product,
-- rounding, saturation into the output registers.  Outputs hold while
-- out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_adc_scale is
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    adc_a     : in  std_logic_vector(mc_fix_width(mc_fmt_adc_code_c) - 1 downto 0);
    adc_b     : in  std_logic_vector(mc_fix_width(mc_fmt_adc_code_c) - 1 downto 0);
    out_valid : out std_logic;
    i_a       : out std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0);
    i_b       : out std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0)
  );
end entity mc_adc_scale;

architecture rtl of mc_adc_scale is
  constant adc_fmt_c : mc_fix_fmt_t := mc_fmt_adc_code_c;
  constant d_fmt_c   : mc_fix_fmt_t := mc_fix_sub_fmt(adc_fmt_c, mc_adc_offset_fmt_c);
  constant i_fmt_c   : mc_fix_fmt_t := mc_fmt_i_phase_c;

  subtype d_word_t is std_logic_vector(mc_fix_width(d_fmt_c) - 1 downto 0);
  subtype i_word_t is std_logic_vector(mc_fix_width(i_fmt_c) - 1 downto 0);

  signal da_r, db_r : d_word_t;
  signal v1_r       : std_logic := '0';
  signal ia_r, ib_r : i_word_t := (others => '0');
  signal v2_r       : std_logic := '0';
begin

  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      -- stage 1: exact offset subtraction
      if in_valid = '1' then
        da_r <= mc_fix_sub(adc_a, adc_fmt_c, mc_adc_offset_c, mc_adc_offset_fmt_c, d_fmt_c,
                           mc_fix_rnd_floor, mc_fix_ovf_wrap);
        db_r <= mc_fix_sub(adc_b, adc_fmt_c, mc_adc_offset_c, mc_adc_offset_fmt_c, d_fmt_c,
                           mc_fix_rnd_floor, mc_fix_ovf_wrap);
      end if;
      v1_r <= in_valid;
      -- stage 2: scale, round, saturate
      if v1_r = '1' then
        ia_r <= mc_fix_mult(da_r, d_fmt_c, mc_adc_scale_c, mc_adc_scale_fmt_c, i_fmt_c,
                            mc_fix_rnd_half_up, mc_fix_ovf_sat);
        ib_r <= mc_fix_mult(db_r, d_fmt_c, mc_adc_scale_c, mc_adc_scale_fmt_c, i_fmt_c,
                            mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      v2_r <= v1_r;
      if rst = '1' then
        v1_r <= '0';
        v2_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v2_r;
  i_a       <= ia_r;
  i_b       <= ib_r;

end architecture rtl;
