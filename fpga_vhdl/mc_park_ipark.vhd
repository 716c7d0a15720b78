-- mc_park_ipark: Park and inverse Park on one set of four multipliers, for
-- mc_current_loop, where the two never run in the same clock (Park before
-- the current PI, inverse Park after it); mc_park and mc_ipark are it with
-- the inverse input tied.
--
-- Bit-true: with inverse = '0' the result is mc_park's (i_d, i_q), with
-- inverse = '1' mc_ipark's (v_alpha, v_beta) (its model: firmware_model/fpga/mc_park_ipark.py):
--
--   Park:          i_d     = i_alpha cos + i_beta sin,  i_q    = i_beta cos - i_alpha sin
--   inverse Park:  v_alpha = v_d cos - v_q sin,         v_beta = v_q cos + v_d sin
--
-- Scaling and overflow: the operand pair of the selected transform is
-- widened exactly to one common format (the larger integer and fractional
-- parts of mc_fmt_i_alpha_beta_c and mc_fmt_v_dq_c), so the four exact
-- products, and each output's exact sum or difference, have the values of
-- the models'; each is rounded once (HALF_UP) to the transform's output
-- format, then SAT -- the same codes as mc_park / mc_ipark (their models;
-- cocotb_tests/test_mc_current_loop.py proves the top equal to the
-- composition of the block models).
--
-- Timing: latency 4 cycles, one vector per clock (either transform): cycle
-- 1 the operands of the transform registered, cycle 2 the products (one
-- 18x18 multiplier each, into its output register), cycle 3 the exact sums
-- and differences, cycle 4 rounding and saturation into the output
-- registers of that transform; out_valid_p / out_valid_i strobe for the Park / the
-- inverse Park result.  Each transform's outputs hold until its next result.

library ieee;
use ieee.std_logic_1164.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;

entity mc_park_ipark is
  port (
    clk         : in  std_logic;
    rst         : in  std_logic;   -- synchronous, active high
    in_valid    : in  std_logic;
    inverse     : in  std_logic;   -- '0': Park of (i_alpha, i_beta), '1': inverse Park of (v_d, v_q)
    i_alpha     : in  std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
    i_beta      : in  std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
    v_d         : in  std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    v_q         : in  std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    sin         : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    cos         : in  std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
    out_valid_p : out std_logic;
    i_d         : out std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q         : out std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    out_valid_i : out std_logic;
    v_alpha     : out std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0);
    v_beta      : out std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0)
  );
end entity mc_park_ipark;

architecture rtl of mc_park_ipark is
  constant pa_fmt_c : mc_fix_fmt_t := mc_fmt_i_alpha_beta_c;   -- Park operands
  constant ia_fmt_c : mc_fix_fmt_t := mc_fmt_v_dq_c;           -- inverse Park operands
  -- the common operand format: holds both exactly
  constant x_fmt_c  : mc_fix_fmt_t := (s => 1, i => maximum(pa_fmt_c.i, ia_fmt_c.i), f => maximum(pa_fmt_c.f, ia_fmt_c.f));
  constant sc_fmt_c : mc_fix_fmt_t := mc_fmt_sin_cos_c;
  constant p_fmt_c  : mc_fix_fmt_t := mc_fix_mult_fmt(x_fmt_c, sc_fmt_c);

  subtype x_word_t is std_logic_vector(mc_fix_width(x_fmt_c) - 1 downto 0);
  subtype p_word_t is std_logic_vector(mc_fix_width(p_fmt_c) - 1 downto 0);

  constant s_fmt_c  : mc_fix_fmt_t := mc_fix_add_fmt(p_fmt_c, p_fmt_c);   -- an exact sum of two products
  subtype s_word_t is std_logic_vector(mc_fix_width(s_fmt_c) - 1 downto 0);
  subtype sc_word_t is std_logic_vector(mc_fix_width(sc_fmt_c) - 1 downto 0);

  signal x_r, y_r               : x_word_t;
  signal sin_r, cos_r           : sc_word_t;
  signal xc_r, ys_r, yc_r, xs_r : p_word_t;
  signal s1_r, s2_r             : s_word_t;   -- Park: xc + ys, yc - xs; inverse: xc - ys, yc + xs
  signal v_r, inv_r             : std_logic_vector(1 to 3) := (others => '0');
  signal id_r, iq_r             : std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0) := (others => '0');
  signal va_r, vb_r             : std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0) := (others => '0');
  signal vp_r, vi_r             : std_logic := '0';
begin

  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      -- cycle 1: the operands of the transform
      if in_valid = '1' then
        if inverse = '1' then
          x_r <= mc_fix_resize(v_d, ia_fmt_c, x_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          y_r <= mc_fix_resize(v_q, ia_fmt_c, x_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        else
          x_r <= mc_fix_resize(i_alpha, pa_fmt_c, x_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          y_r <= mc_fix_resize(i_beta, pa_fmt_c, x_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        end if;
        sin_r <= sin;
        cos_r <= cos;
      end if;
      v_r   <= in_valid & v_r(1 to 2);
      inv_r <= inverse & inv_r(1 to 2);
      -- cycles 2 and 3 load only with their valid bit (clock enables: an idle stage
      -- holds, and a simulator does not re-evaluate its products every clock)
      -- cycle 2: the exact products
      if v_r(1) = '1' then
        xc_r <= mc_fix_mult(x_r, x_fmt_c, cos_r, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        ys_r <= mc_fix_mult(y_r, x_fmt_c, sin_r, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        yc_r <= mc_fix_mult(y_r, x_fmt_c, cos_r, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        xs_r <= mc_fix_mult(x_r, x_fmt_c, sin_r, sc_fmt_c, p_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
      end if;
      -- cycle 3: the exact sums and differences of the transform
      if v_r(2) = '1' then
        if inv_r(2) = '1' then
          s1_r <= mc_fix_sub(xc_r, p_fmt_c, ys_r, p_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          s2_r <= mc_fix_add(yc_r, p_fmt_c, xs_r, p_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        else
          s1_r <= mc_fix_add(xc_r, p_fmt_c, ys_r, p_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
          s2_r <= mc_fix_sub(yc_r, p_fmt_c, xs_r, p_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        end if;
      end if;
      -- cycle 4: one rounding (HALF_UP), SAT, into the outputs of the transform
      vp_r <= v_r(3) and not inv_r(3);
      vi_r <= v_r(3) and inv_r(3);
      if v_r(3) = '1' and inv_r(3) = '0' then
        id_r <= mc_fix_resize(s1_r, s_fmt_c, mc_fmt_i_dq_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        iq_r <= mc_fix_resize(s2_r, s_fmt_c, mc_fmt_i_dq_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      if v_r(3) = '1' and inv_r(3) = '1' then
        va_r <= mc_fix_resize(s1_r, s_fmt_c, mc_fmt_v_alpha_beta_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        vb_r <= mc_fix_resize(s2_r, s_fmt_c, mc_fmt_v_alpha_beta_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      if rst = '1' then
        v_r  <= (others => '0');
        vp_r <= '0';
        vi_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid_p <= vp_r;
  i_d         <= id_r;
  i_q         <= iq_r;
  out_valid_i <= vi_r;
  v_alpha     <= va_r;
  v_beta      <= vb_r;

end architecture rtl;
