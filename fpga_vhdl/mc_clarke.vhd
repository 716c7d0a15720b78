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
-- Timing (the contract of firmware_model/fpga/_block.py): latency 6 cycles,
-- one pair per clock.  Cycle 1: the sum (i_a delayed); cycles 2-5: the
-- exact product on 18x18 multipliers (mc_mult); cycle 6: rounding,
-- saturation into the output registers (every stage closes at 100 MHz with
-- margin: hilkit fpga timing).  Outputs hold while out_valid = '0'.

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
  constant p_fmt_c   : mc_fix_fmt_t := mc_fix_mult_fmt(s_fmt_c, k_fmt_c);   -- the exact product
  constant sw_c      : natural := mc_fix_width(s_fmt_c);
  constant kw_c      : natural := mc_fix_width(k_fmt_c) + 1 - k_fmt_c.s;    -- k as a signed operand

  subtype in_word_t  is std_logic_vector(mc_fix_width(in_fmt_c) - 1 downto 0);
  subtype out_word_t is std_logic_vector(mc_fix_width(out_fmt_c) - 1 downto 0);

  -- k as a signed multiplier operand (an unsigned code zero-extended)
  function k_op return signed is
  begin
    if k_fmt_c.s = 1 then
      return signed(k_c);
    end if;
    return signed('0' & k_c);
  end function;
  constant k_op_c : signed(kw_c - 1 downto 0) := k_op;

  type a_pipe_t is array (1 to 5) of in_word_t;
  signal a_r             : a_pipe_t;                          -- i_a, delayed with the product
  signal s_r             : std_logic_vector(sw_c - 1 downto 0);
  signal p               : signed(sw_c + kw_c - 1 downto 0);  -- s_r k, 4 clocks later
  signal v_r             : std_logic_vector(1 to 5) := (others => '0');
  signal alpha_r, beta_r : out_word_t := (others => '0');
  signal v5_r            : std_logic := '0';
begin

  -- stages 2-5: the exact product s k (mc_mult)
  u_mult : entity work.mc_mult
    generic map (a_w => sw_c, b_w => kw_c)
    port map (clk => clk, en => v_r(1), a => signed(s_r), b => k_op_c, p => p);

  p_reg : process (clk)
    variable b2_v : std_logic_vector(mc_fix_width(b2_fmt_c) - 1 downto 0);
  begin
    if rising_edge(clk) then
      -- stage 1: exact i_a + 2 i_b
      if in_valid = '1' then
        b2_v   := mc_fix_shift(i_b, in_fmt_c, 1, b2_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        s_r    <= mc_fix_add(i_a, in_fmt_c, b2_v, b2_fmt_c, s_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
        a_r(1) <= i_a;
      end if;
      -- (each stage of the delay line loads with its valid bit: an idle one holds)
      for k in 1 to 4 loop
        if v_r(k) = '1' then
          a_r(k + 1) <= a_r(k);
        end if;
      end loop;
      v_r <= in_valid & v_r(1 to 4);
      -- stage 6: the product rounded, saturated (mc_fix_mult's rounding of its exact product)
      if v_r(5) = '1' then
        beta_r  <= mc_fix_resize(std_logic_vector(p(mc_fix_width(p_fmt_c) - 1 downto 0)), p_fmt_c, out_fmt_c,
                                 mc_fix_rnd_half_up, mc_fix_ovf_sat);
        alpha_r <= mc_fix_resize(a_r(5), in_fmt_c, out_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      v5_r <= v_r(5);
      if rst = '1' then
        v_r  <= (others => '0');
        v5_r <= '0';
      end if;
    end if;
  end process p_reg;

  out_valid <= v5_r;
  i_alpha   <= alpha_r;
  i_beta    <= beta_r;

end architecture rtl;
