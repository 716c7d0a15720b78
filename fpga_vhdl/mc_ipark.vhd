-- mc_ipark: rotor-frame voltage references to the stationary frame.
--
-- Bit-true twin of firmware_model/fpga/mc_ipark.py (class mc_ipark), which
-- documents the arithmetic and its error bound; the benches prove the two
-- equal (cocotb_tests/test_mc_ipark.py).
--
--   v_alpha = v_d cos - v_q sin
--   v_beta  = v_q cos + v_d sin
--
-- Scaling and overflow: four exact products; each output their exact sum or
-- difference rounded once (HALF_UP) to mc_fmt_v_alpha_beta_c, then SAT.
--
-- Timing (the contract of firmware_model/fpga/_block.py): latency 2 cycles,
-- one vector per clock.  Cycle 1: the four products (registered: the
-- multiplier outputs); cycle 2: sum/difference, rounding, saturation into
-- the output registers.  Outputs hold while out_valid = '0'.

library ieee;
use ieee.std_logic_1164.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_ipark is
  port (
    clk       : in  std_logic;
    rst       : in  std_logic;   -- synchronous, active high
    in_valid  : in  std_logic;
    v_d       : in  std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    v_q       : in  std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    sin       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    cos       : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    out_valid : out std_logic;
    v_alpha   : out std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0);
    v_beta    : out std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0)
  );
end entity mc_ipark;

architecture rtl of mc_ipark is
  constant x_fmt_c  : mc_fix_fmt_t := mc_fmt_v_dq_c;
  constant sc_fmt_c : mc_fix_fmt_t := mc_fmt_sin_cos_c;
  constant p_fmt_c  : mc_fix_fmt_t := mc_fix_mult_fmt(x_fmt_c, sc_fmt_c);
  constant r_fmt_c  : mc_fix_fmt_t := mc_fmt_v_alpha_beta_c;

  subtype p_word_t is std_logic_vector(mc_fix_width(p_fmt_c) - 1 downto 0);
  subtype r_word_t is std_logic_vector(mc_fix_width(r_fmt_c) - 1 downto 0);

  signal xc_r, ys_r, yc_r, xs_r : p_word_t;
  signal v1_r                   : std_logic := '0';
  signal al_r, be_r              : r_word_t := (others => '0');
  signal v2_r                   : std_logic := '0';
begin

  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      -- stage 1: exact products
      if in_valid = '1' then
        xc_r <= mc_fix_mult(v_d, x_fmt_c, cos, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        ys_r <= mc_fix_mult(v_q, x_fmt_c, sin, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        yc_r <= mc_fix_mult(v_q, x_fmt_c, cos, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        xs_r <= mc_fix_mult(v_d, x_fmt_c, sin, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
      end if;
      v1_r <= in_valid;
      -- stage 2: one rounding of the exact sum, saturation
      if v1_r = '1' then
        al_r <= mc_fix_sub(xc_r, p_fmt_c, ys_r, p_fmt_c, r_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        be_r <= mc_fix_add(yc_r, p_fmt_c, xs_r, p_fmt_c, r_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      v2_r <= v1_r;
      if rst = '1' then
        v1_r <= '0';
        v2_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v2_r;
  v_alpha   <= al_r;
  v_beta    <= be_r;

end architecture rtl;
