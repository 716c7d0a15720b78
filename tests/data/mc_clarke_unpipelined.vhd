-- mc_clarke: amplitude-invariant Clarke transform from two phase currents.
--
-- Bit-true twin of firmware_model/fpga/mc_clarke.py (class mc_clarke), which
-- documents the arithmetic and its error bound; the benches prove the two
-- equal (cocotb_tests/test_mc_clarke.py).
--
--   i_alpha = i_a
--   i_beta  = (i_a + 2 i_b) * k,   k = mc_clarke_inv_sqrt3_c (1/sqrt(3), generated)
--
-- Scaling and overflow: i_a + 2 i_b exact (2 i_b is a shift), the product
-- exact; one rounding (HALF_UP) to mc_fmt_i_alpha_beta_c, then SAT.  i_alpha
-- is i_a resized (HALF_UP, SAT): exact for equal formats.
--
-- The un-pipelined mc_clarke (before issue 17), kept for the timing test: the
-- flow must report it failing at 100 MHz and name its path (product into
-- rounding and saturation in one clock).
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 2 cycles,
-- one pair per clock.  Cycle 1: the sum (i_a delayed); cycle 2: product,
-- rounding, saturation into the output registers.  Outputs hold while
-- out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_clarke is
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    i_a       : in  std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0);
    i_b       : in  std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0);
    out_valid : out std_logic;
    i_alpha   : out std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
    i_beta    : out std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0)
  );
end entity mc_clarke;

architecture rtl of mc_clarke is
  constant in_fmt_c  : mc_fix_fmt_t := mc_fmt_i_phase_c;
  constant out_fmt_c : mc_fix_fmt_t := mc_fmt_i_alpha_beta_c;
  constant k_fmt_c   : mc_fix_fmt_t := mc_clarke_inv_sqrt3_fmt_c;
  constant k_c       : std_logic_vector(mc_fix_width(k_fmt_c) - 1 downto 0) := mc_clarke_inv_sqrt3_c;
  constant b2_fmt_c  : mc_fix_fmt_t := mc_fix_shift_fmt(in_fmt_c, 1);
  constant s_fmt_c   : mc_fix_fmt_t := mc_fix_add_fmt(in_fmt_c, b2_fmt_c);

  subtype in_word_t  is std_logic_vector(mc_fix_width(in_fmt_c) - 1 downto 0);
  subtype out_word_t is std_logic_vector(mc_fix_width(out_fmt_c) - 1 downto 0);

  signal a_r             : in_word_t;
  signal s_r             : std_logic_vector(mc_fix_width(s_fmt_c) - 1 downto 0);
  signal v1_r            : std_logic := '0';
  signal alpha_r, beta_r : out_word_t := (others => '0');
  signal v2_r            : std_logic := '0';
begin

  p_reg : process (clk)
    variable b2_v : std_logic_vector(mc_fix_width(b2_fmt_c) - 1 downto 0);
  begin
    if rising_edge(clk) then
      -- stage 1: exact i_a + 2 i_b
      if in_valid = '1' then
        b2_v := mc_fix_shift(i_b, in_fmt_c, 1, b2_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        s_r  <= mc_fix_add(i_a, in_fmt_c, b2_v, b2_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        a_r  <= i_a;
      end if;
      v1_r <= in_valid;
      -- stage 2: times 1/sqrt(3), round, saturate
      if v1_r = '1' then
        beta_r  <= mc_fix_mult(s_r, s_fmt_c, k_c, k_fmt_c, out_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        alpha_r <= mc_fix_resize(a_r, in_fmt_c, out_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      v2_r <= v1_r;
      if rst = '1' then
        v1_r <= '0';
        v2_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v2_r;
  i_alpha   <= alpha_r;
  i_beta    <= beta_r;

end architecture rtl;
